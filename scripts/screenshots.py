"""Every kind of file a run writes, opened in Rerun's web viewer in headless Chromium, a screenshot of each, judged.

    python scripts/screenshots.py --run-dir runs/synthetic_mix [--out docs/images/viewer] [FILE.mcap ...]

Each file goes through `swam view`'s preparation (Rerun's MCAP loader and the blueprint of swam_pipeline.viewer),
then `rerun --serve-web` serves it and tools/viewer/screenshot.mjs (node; `make viewer-setup` installs its two npm
packages) opens it in @sparticuz/chromium and waits on the viewer's own state before shooting. A shot passes when the
viewer shows every panel of the layout, no view carries an error report, the page logged no error, and each panel's
region is not blank (the standard deviation of its grey levels above BLANK_STD). Writes <out>/<file>.png and
<out>/checks.json; exits non-zero when a file fails.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stages.view import copy_messages, prepare, rerun_command  # noqa: E402
from swam_pipeline.errors import InputError  # noqa: E402

TOOLS = ROOT / "tools" / "viewer"
WIDTH, HEIGHT = 1600, 1000
# The viewer's chrome around the panels: its top bar and the collapsed time panel (pixels at 1600 x 1000).
TOP, BOTTOM = 40, 40
BLANK_STD = 2.0
# Files larger than this are shown from their first SLICE_SECONDS of log time (a browser tab holds a few hundred MB).
LARGE_FILE, SLICE_SECONDS = 40_000_000, 120.0
# Messages the page logs that are not the viewer's errors: a font or analytics host it cannot reach offline.
HARMLESS = ("ERR_NAME_NOT_RESOLVED", "ERR_INTERNET_DISCONNECTED", "favicon")
# The files a run writes that the docs show, in pipeline order (each where it exists).
RUN_FILES = (
    "01_decoded.mcap",
    "02_depth.mcap",
    "03_latents.mcap",
    "04_denoised.mcap",
    "05_plan.mcap",
    "05_baselines.mcap",
    "06_scores.mcap",
    "ckpt/train_log.mcap",
    "07_navigate.mcap",
)


# Files shown with another's messages at their stamps: the plan's predicted frames beside the true ones.
BESIDE = {"05_plan.mcap": ("01_decoded.mcap",)}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def panel_regions(panels: list[str], has_images: bool, right: list[str]) -> dict[str, tuple[int, int, int, int]]:
    """(x0, y0, x1, y1) of each panel as the blueprint lays them out: the images stacked (or two columns of them past
    three) on the left, the 3D view and the table stacked on the right, equal shares."""
    images = [p for p in panels if p not in right]
    columns = int(bool(images)) + int(bool(right))
    width = WIDTH // max(columns, 1)
    regions = {}

    def stack(names, x0, x1, across=1):
        rows = -(-len(names) // across)
        height = (HEIGHT - TOP - BOTTOM) / max(rows, 1)
        for i, name in enumerate(names):
            column, row = i % across, i // across
            cell = (x1 - x0) / across
            regions[name] = (
                int(x0 + column * cell),
                int(TOP + row * height),
                int(x0 + (column + 1) * cell),
                int(TOP + (row + 1) * height),
            )

    if images:
        stack(images, 0, width, 2 if len(images) > 3 else 1)
    if right:
        stack(right, WIDTH - width if images else 0, WIDTH)
    return regions


def blank_panels(png: pathlib.Path, regions: dict) -> dict[str, float]:
    """Each region's grey-level standard deviation, inside a margin of a tenth of it."""
    import cv2

    grey = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise InputError(png, "not a readable PNG")
    spread = {}
    for name, (x0, y0, x1, y1) in regions.items():
        dx, dy = (x1 - x0) // 10, (y1 - y0) // 10
        spread[name] = float(np.std(grey[y0 + dy : y1 - dy, x0 + dx : x1 - dx]))
    return spread


def first_seconds(path: pathlib.Path, work: pathlib.Path, seconds: float) -> pathlib.Path:
    """A copy of the file's first `seconds` of log time, for files too large for a browser tab: the picture is of the
    file's start."""
    from mcap.reader import make_reader

    with path.open("rb") as source:
        start = make_reader(source).get_summary().statistics.message_start_time
    return copy_messages(path, work / path.name, lambda _, log_time: log_time < start + int(seconds * 1e9))


def record_live(run_dir: pathlib.Path, work: pathlib.Path, seconds: float = 40.0) -> pathlib.Path | None:
    """A `swam live` session's recording: the run's checkpoint planning the first `seconds` of its decoded frames,
    streamed by `swam replay` at 4 Hz over zenoh on loopback. None without a checkpoint."""
    planner = run_dir / "ckpt" / "planner.json"
    if not planner.is_file() or not (run_dir / "01_decoded.mcap").is_file():
        return None
    info = json.loads(planner.read_text())
    spacing = (info.get("metric_waypoint_spacings") or [info["metric_waypoint_spacing"]])[0]
    frames = first_seconds(run_dir / "01_decoded.mcap", work / "live", seconds)
    record = work / "live" / "live.mcap"
    record.unlink(missing_ok=True)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    swam = [sys.executable, "-m", "stages.cli"]
    live = subprocess.Popen(
        [
            *swam,
            "live",
            "--ckpt",
            str(run_dir / "ckpt"),
            "--spacing",
            str(spacing),
            "--listen",
            endpoint,
            "--record",
            str(record),
            "--threads",
            "1",
        ],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for line in live.stderr:  # planning starts once the model is loaded
            if "ready:" in line:
                break
        subprocess.run(
            [*swam, "replay", str(frames), "--connect", endpoint, "--hz", "4"],
            cwd=ROOT,
            check=True,
            capture_output=True,
            timeout=seconds * 3 + 60,
        )
    finally:
        live.send_signal(signal.SIGINT)
        live.communicate(timeout=60)
    return record if record.is_file() else None


def record_ros2(run_dir: pathlib.Path, work: pathlib.Path, seconds: float = 10.0) -> pathlib.Path | None:
    """A `swam live --ros2 bridge` session's recording: bench_live's ROS 2 robot sends the run's frames as
    sensor_msgs/CompressedImage CDR at 4 Hz and reads the nav_msgs/Path plans. None without a checkpoint."""
    if not (run_dir / "ckpt" / "planner.json").is_file() or not (run_dir / "01_decoded.mcap").is_file():
        return None
    record = work / "ros2" / "ros2_session.mcap"
    record.parent.mkdir(parents=True, exist_ok=True)
    record.unlink(missing_ok=True)
    bench = [sys.executable, str(ROOT / "bench" / "bench_live.py"), "--ckpt", str(run_dir / "ckpt"), "--decoded"]
    bench += [str(run_dir / "01_decoded.mcap"), "--ros2", "bridge", "--rates", "4", "--seconds", str(seconds)]
    subprocess.run([*bench, "--record", str(record)], cwd=ROOT, check=True, capture_output=True, timeout=600)
    return record if record.is_file() else None


def shoot(path: pathlib.Path, out: pathlib.Path, work: pathlib.Path, timeout: int = 240, beside=()) -> dict:
    source = path
    if path.stat().st_size > LARGE_FILE:
        path = first_seconds(path, work / "sliced", SLICE_SECONDS)
    rrds, rbl, plan = prepare(path, work, [p for p in beside if p.is_file()])
    web, data = _free_port(), _free_port()
    server = subprocess.Popen(
        [
            rerun_command(),
            "--serve-web",
            "--web-viewer-port",
            str(web),
            "--port",
            str(data),
            *map(str, rrds),
            str(rbl),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the CLI starts the viewer server as a child: the whole group is stopped
    )
    png = (out / f"{path.stem}.png").resolve()  # node runs in tools/viewer
    try:
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{data}%2Frelay&renderer=webgl&hide_welcome_screen=true"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", web)) == 0:
                    break
            time.sleep(0.2)
        try:
            shot = subprocess.run(
                [
                    "node",
                    str(TOOLS / "screenshot.mjs"),
                    url,
                    str(png),
                    "--width",
                    str(WIDTH),
                    "--height",
                    str(HEIGHT),
                    "--timeout",
                    str(timeout),
                ],
                capture_output=True,
                text=True,
                timeout=timeout + 60,
                cwd=TOOLS,
            )
        except subprocess.TimeoutExpired:
            return {
                "file": path.name,
                "passed": False,
                "problems": [f"the viewer did not show it in {timeout + 60} s"],
            }
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(30)
    if shot.returncode != 0:
        lines = shot.stderr.strip().splitlines()
        cause = next((line for line in lines if "Error" in line), lines[-1] if lines else "no message")
        return {"file": path.name, "passed": False, "problems": [f"the viewer did not come up: {cause.strip()}"]}
    seen = json.loads(shot.stdout.strip().splitlines()[-1])
    right = [name for name in plan.panels if name == "3D" or name.startswith("plots:") or name == "messages"]
    spread = blank_panels(png, panel_regions(plan.panels, bool(plan.images), right))
    views = {view["name"] for view in seen["views"]}
    problems = [
        f"no {name} panel in the viewer"
        for name in plan.panels
        if not any(v.startswith(name.split(" (")[0]) for v in views)
    ]
    problems += [
        f"{view['name']}: {report['severity']}: {report['summary']}"
        for view in seen["views"]
        for report in view["reports"]
        if report["severity"].lower() in ("error", "warning")
    ]
    problems += [f"page error: {text}" for text in seen["errors"] if not any(h in text for h in HARMLESS)]
    problems += [f"{name} is blank (grey std {value:.1f})" for name, value in spread.items() if value < BLANK_STD]
    return {
        "file": path.name,
        "sliced_to_s": SLICE_SECONDS if source != path else None,
        "png": str(png.relative_to(ROOT)) if png.is_relative_to(ROOT) else str(png),
        "passed": not problems,
        "problems": problems,
        "panels": plan.panels,
        "panel_grey_std": {name: round(value, 1) for name, value in spread.items()},
        "depth_ranges": {topic: list(r) for topic, r in plan.depth.items()},
        "timelines": [t["name"] for t in seen["timelines"]],
        "seconds": seen["seconds"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="*", type=pathlib.Path, help="MCAP files (default: the run's, RUN_FILES)")
    parser.add_argument("--run-dir", type=pathlib.Path, default=ROOT / "runs" / "synthetic_mix")
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "images" / "viewer")
    parser.add_argument("--timeout", type=int, default=240, help="seconds a file may take to show")
    parser.add_argument("--no-live", action="store_true", help="without the live and ROS 2 sessions' recordings")
    args = parser.parse_args(argv)
    if not (TOOLS / "node_modules" / "puppeteer-core").is_dir():
        print(
            "screenshots: the headless browser is not installed: make viewer-setup (npm, tools/viewer)",
            file=sys.stderr,
        )
        return 2
    files = args.files or [args.run_dir / name for name in RUN_FILES if (args.run_dir / name).is_file()]
    if not args.files and not args.no_live:
        for record in (record_live, record_ros2):
            if (recorded := record(args.run_dir, ROOT / ".cache" / "screenshots")) is not None:
                files.append(recorded)
    if not files:
        print(f"screenshots: no run files in {args.run_dir}: make pipeline first, or name the files", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    checks = []
    for path in files:
        try:
            beside = [path.parent / name for name in BESIDE.get(path.name, ())]
            check = shoot(path, args.out, ROOT / ".cache" / "screenshots" / path.parent.name, args.timeout, beside)
        except InputError as error:
            check = {"file": path.name, "passed": False, "problems": [str(error)]}
        checks.append(check)
        verdict = "ok" if check["passed"] else "FAILED: " + "; ".join(check["problems"])
        print(f"screenshots: {path.name}: {verdict}", flush=True)
    # the other files' checks of an earlier call stay, each file's latest replacing its own
    record = args.out / "checks.json"
    earlier = json.loads(record.read_text()) if record.is_file() else []
    shot = {check["file"] for check in checks}
    record.write_text(json.dumps([c for c in earlier if c["file"] not in shot] + checks, indent=2) + "\n")
    return 0 if all(check["passed"] for check in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
