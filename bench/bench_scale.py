"""Every stage at the dataset's real size: peak RSS and time per 1,000 trajectories, worlds of 1,000 to 16,000.

    python bench/bench_scale.py [--sizes 1000,4000,8000] [--root runs/scale] [--rows docs/results/scale.jsonl]

For each size it renders a world of that many trajectories (the outdoor style, 40 frames at 4 Hz, at the tiny preset's
64-pixel frames, every trajectory its own route), then runs every stage of `make pipeline` on it, each in its own
process as `swam <stage>`: decode, fit-depth, depth, fit-vae, latents, train, denoise, refine, train --world-model,
baselines and score. Memory is the point, not the models: the training stages run a few steps (their data loading is
what grows with the dataset), the fits a short budget. Each stage's wall time and peak RSS come from the run folder's
stage_log.jsonl; each is appended to --rows the moment it is measured, with the commit, and a stage that has its row
is not measured again (the bench resumes where a lost machine left it; a folder lost with the machine is rebuilt).

At the smallest size the per-frame stages also run under torchrun with 2 processes (one thread each) beside the one
process at one thread: their times, and whether the merged outputs equal the single-process ones.

Prints a table: each stage's peak RSS at every size, its growth from the smallest, and seconds per 1,000 trajectories.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import shutil
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SWAM = [sys.executable, "-m", "stages.cli"]
TEST_TRAJECTORIES = 60
QUERIES = 60


def stages(data: pathlib.Path, run: pathlib.Path) -> list[tuple[str, list[str]]]:
    """(the row's name, the stage's command line) in pipeline order."""
    r = ["--run-dir", str(run)]
    return [
        ("decode", ["decode", "--data", "synthetic", "--data-dir", str(data), "--queries", str(QUERIES), *r]),
        ("fit-depth", ["fit-depth", *r, "--preset", "tiny", "--budget-minutes", "0.5"]),
        ("depth", ["depth", *r]),
        ("fit-vae", ["fit-vae", *r, "--preset", "tiny", "--steps", "60"]),
        ("latents", ["latents", *r]),
        ("train", ["train", *r, "--preset", "tiny", "--steps", "20"]),
        ("denoise", ["denoise", *r, "--seeds", "1"]),
        ("refine", ["refine", *r, "--no-frames"]),
        ("train --world-model", ["train", *r, "--preset", "tiny", "--steps", "20", "--world-model"]),
        ("baselines", ["baselines", *r, "--preset", "tiny", "--steps", "20", "--seeds", "1"]),
        ("score", ["score", *r, "--no-diagnostics"]),
    ]


def commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def read_rows(path: pathlib.Path) -> list[dict]:
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def append_row(path: pathlib.Path, row: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as handle:
        handle.write(json.dumps(row, sort_keys=True) + "\n")
    print(json.dumps(row, sort_keys=True), flush=True)


def last_log_row(run: pathlib.Path, stage: str) -> dict | None:
    rows = [r for r in read_rows(run / "stage_log.jsonl") if r.get("stage") == stage and r.get("rank", 0) == 0]
    return rows[-1] if rows else None


def run_stage(argv: list[str], env: dict | None = None) -> float:
    began = time.perf_counter()
    result = subprocess.run(
        [*SWAM, *argv], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}, stderr=subprocess.PIPE
    )
    if result.returncode:
        sys.stderr.write(result.stderr.decode(errors="replace")[-4000:])
        raise SystemExit(f"bench_scale: swam {' '.join(argv)} failed with exit status {result.returncode}")
    return time.perf_counter() - began


def render(size: int, data: pathlib.Path, force: bool) -> float:
    train = size - TEST_TRAJECTORIES
    argv = ["world", "--preset", "tiny", "--style", "outdoor", "--train", str(train), "--test", str(TEST_TRAJECTORIES)]
    return run_stage([*argv, "--queries", str(QUERIES), "--out", str(data)] + (["--force"] if force else []))


def measure_size(size: int, root: pathlib.Path, rows_path: pathlib.Path, done: set, base: dict) -> None:
    data, run = root / str(size) / "data", root / str(size) / "run"
    run.mkdir(parents=True, exist_ok=True)
    if (size, "world") not in done:
        seconds = render(size, data, force=True)
        append_row(rows_path, {**base, "size": size, "stage": "world", "seconds": round(seconds, 1)})
    else:
        render(size, data, force=False)  # up to date unless the folder went with a machine
    for name, argv in stages(data, run):
        if (size, name) in done:
            run_stage(argv)  # rebuilt when it went with a machine, else up to date at once
            continue
        run_stage([*argv, "--fresh" if argv[0] == "train" else "--force"])
        logged = last_log_row(run, name)
        append_row(
            rows_path,
            {
                **base,
                "size": size,
                "stage": name,
                "seconds": logged["seconds"],
                "peak_rss_mb": logged["peak_rss_mb"],
                "seconds_per_1000_trajectories": round(logged["seconds"] * 1000 / size, 1),
            },
        )


def compare_processes(size: int, root: pathlib.Path, rows_path: pathlib.Path, done: set, base: dict) -> None:
    """depth and latents at one process and at two (torchrun), one thread each: times and equal outputs."""
    from swam_pipeline.mcap_io import ChannelReader

    run = root / str(size) / "run"
    for stage, output in (("depth", "02_depth.mcap"), ("latents", "03_latents.mcap")):
        if (size, f"{stage} x2") in done:
            continue
        single = run / f"single_{output}"
        one = run_stage([stage, "--run-dir", str(run), "--force"], {"OMP_NUM_THREADS": "1"})
        shutil.copy2(run / output, single)
        began = time.perf_counter()
        port = str(29500 + os.getpid() % 400)
        result = subprocess.run(
            [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", port]
            + ["-m", "stages.cli", stage, "--run-dir", str(run), "--force"],
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"},
            stderr=subprocess.PIPE,
        )
        two = time.perf_counter() - began
        if result.returncode:
            sys.stderr.write(result.stderr.decode(errors="replace")[-4000:])
            raise SystemExit(f"bench_scale: torchrun {stage} failed")
        identical = single.read_bytes() == (run / output).read_bytes()
        a, b = ChannelReader(single), ChannelReader(run / output)
        same = [x.message == y.message for x, y in zip(a.messages(raw=True), b.messages(raw=True), strict=True)]
        single.unlink()
        append_row(
            rows_path,
            {
                **base,
                "size": size,
                "stage": f"{stage} x2",
                "seconds_one_process_one_thread": round(one, 1),
                "seconds_two_processes": round(two, 1),
                "messages": len(same),
                "messages_equal": sum(same),
                "bytes_identical": identical,
            },
        )


def table(rows: list[dict], sizes: list[int]) -> str:
    names = ["world"] + [name for name, _ in stages(pathlib.Path("."), pathlib.Path("."))]
    by = {(r["size"], r["stage"]): r for r in rows}
    lines = [
        "| stage | " + " | ".join(f"peak RSS at {s:,} (MB)" for s in sizes) + " | growth | s per 1,000 trajectories |",
        "|---|" + "---|" * (len(sizes) + 2),
    ]
    for name in names:
        if name == "world":  # rendering: its processes' memory is not the pipeline's; its time is
            pace = ", ".join(f"{by[(s, name)]['seconds'] * 1000 / s:.1f}" for s in sizes if (s, name) in by)
            lines.append("| world (rendering) | " + " | ".join("—" for _ in sizes) + f" | | {pace} |")
            continue
        cells = [by.get((s, name), {}).get("peak_rss_mb") for s in sizes]
        known = [c for c in cells if c is not None]
        growth = f"{known[-1] - known[0]:+.0f} MB" if len(known) > 1 else ""
        pace = [by[(s, name)].get("seconds_per_1000_trajectories") for s in sizes if (s, name) in by]
        pace = ", ".join(f"{p:g}" for p in pace if p is not None)
        lines.append(
            f"| {name} | " + " | ".join("?" if c is None else f"{c:,.0f}" for c in cells) + f" | {growth} | {pace} |"
        )
    for r in rows:
        if r["stage"].endswith(" x2"):
            lines.append(
                f"\n{r['stage']} at {r['size']:,}: one process {r['seconds_one_process_one_thread']} s, two "
                f"{r['seconds_two_processes']} s; {r['messages_equal']} of {r['messages']} messages equal, "
                f"{'byte for byte' if r['bytes_identical'] else 'the files differ'}"
            )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="1000,4000,8000", help="trajectories of each world, comma-separated")
    parser.add_argument("--root", type=pathlib.Path, default=ROOT / "runs" / "scale")
    parser.add_argument("--rows", type=pathlib.Path, default=ROOT / "docs" / "results" / "scale.jsonl")
    parser.add_argument("--table-only", action="store_true", help="print the table of the rows there are")
    args = parser.parse_args()
    sizes = sorted(int(s) for s in args.sizes.split(","))
    if not args.table_only:
        base = {
            "commit": commit(),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "date": time.strftime("%Y-%m-%d"),
        }
        for size in sizes:
            done = {(r["size"], r["stage"]) for r in read_rows(args.rows)}
            measure_size(size, args.root, args.rows, done, base)
            if size == sizes[0]:
                compare_processes(size, args.root, args.rows, done, base)
    print(table(read_rows(args.rows), sizes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
