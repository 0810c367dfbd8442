import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)
import collections
import json
import os
import warnings
import pathlib
import pickle
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def write_jpeg(path: pathlib.Path, rng: np.random.Generator, size=(32, 24)) -> None:
    width, height = size
    image = (rng.random((height, width, 3)) * 255).astype(np.uint8)
    ok, buffer = cv2.imencode(".jpg", image)
    assert ok
    path.write_bytes(buffer.tobytes())


def make_gnm_dataset(
    root: pathlib.Path,
    name: str = "recon",
    lengths=None,
    test=("t0",),
    splits=True,
    depth=False,
    eval_queries=None,
    seed=0,
):
    """A small dataset in the NWM/GNM layout: trajectories of the given lengths, JPEGs, traj_data.pkl."""
    lengths = lengths or {"a0": 14, "a1": 12, "t0": 13}
    rng = np.random.default_rng(seed)
    for traj, length in lengths.items():
        folder = root / traj
        folder.mkdir(parents=True)
        for i in range(length):
            write_jpeg(folder / f"{i}.jpg", rng)
        t = np.arange(length) * 0.25
        position = np.stack([0.5 * t, 0.1 * t**2], axis=1)
        yaw = 0.2 * t
        with open(folder / "traj_data.pkl", "wb") as f:
            pickle.dump({"position": position, "yaw": yaw}, f)
        if depth:
            (folder / "depth").mkdir()
            for i in range(length):
                cv2.imwrite(str(folder / "depth" / f"{i}.png"), np.full((24, 32), 1000 + i, np.uint16))
    if splits:
        base = root / "data_splits" / name
        for split, members in (("train", [n for n in lengths if n not in test]), ("test", list(test))):
            (base / split).mkdir(parents=True)
            (base / split / "traj_names.txt").write_text("\n".join(members) + "\n")
        if eval_queries is not None:
            with open(base / "test" / "navigation_eval.pkl", "wb") as f:
                pickle.dump(eval_queries, f)
    return root


@pytest.fixture
def gnm_dataset(tmp_path):
    return make_gnm_dataset(tmp_path / "recon")


def _checker() -> pathlib.Path | None:
    path = os.environ.get("MCAPCHECK")
    if path and pathlib.Path(path).is_file() and shutil.which("node"):
        return pathlib.Path(path)
    return None


@pytest.fixture
def mcapcheck():
    """Checks an MCAP file with Foxglove's own TypeScript readers (../shared/tools/mcapcheck)."""
    checker = _checker()
    if checker is None:
        if os.environ.get("CI"):
            pytest.fail(
                "mcapcheck is required in CI: `make mcapcheck` installs it (needs node/npm and "
                "../shared/tools/mcapcheck)"
            )
        pytest.skip("mcapcheck not installed (run `make mcapcheck`; needs node and npm)")

    def check(path: pathlib.Path) -> dict:
        """Strict: no error and no warning (a ROS 2 session's cdr channels decoded by their ros2msg schemas too)."""
        result = subprocess.run(
            ["node", str(checker), str(path), "--json", "--strict"], capture_output=True, text=True, timeout=120
        )
        assert result.returncode == 0, f"mcapcheck failed on {path}:\n{result.stdout[-4000:]}\n{result.stderr[-2000:]}"
        report = json.loads(result.stdout)
        assert report["ok"] and report["totals"]["errors"] == 0 and not report["warnings"], report["warnings"]
        return report

    return check


# --- Rerun, a second viewer (test_viewer, test_ros2) ---


# Foxglove schema -> the Rerun archetype its MCAP loader makes of it (what the viewer then draws)
@pytest.fixture(autouse=True)
def _ordinary_scheduling(request):
    """Puts this process back under the ordinary scheduler if a test left it under a real-time one (SVT-AV1 did, before
    VideoWriter put it back), and says which: every later child (Rerun's viewer, Chromium) would inherit it and spin
    above the rest of the machine."""
    yield
    if hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        warnings.warn(f"{request.node.nodeid} left the test process under a real-time scheduling policy")


RERUN_ARCHETYPES = {
    "foxglove.CompressedImage": "EncodedImage",
    "foxglove.RawImage": "Image",
    "foxglove.PoseInFrame": "InstancePoses3D",
    "foxglove.PosesInFrame": "InstancePoses3D",
    "foxglove.FrameTransform": "Transform3D",
    "foxglove.CameraCalibration": "Pinhole",
}
CHUNK_LINE = re.compile(r"^Chunk\(\S+\) with (\d+) rows \([^)]*\) - (\S+) - data columns: \[(.*)\]$")


def rerun_cli() -> str | None:
    """Rerun's command line (the viewer extra), or None."""
    from stages.view import rerun_command
    from swam_pipeline.errors import MissingResourceError

    try:
        return rerun_command()
    except MissingResourceError:
        return None


def rerun_entities(rerun: str, path: pathlib.Path, tmp: pathlib.Path) -> dict[tuple[str, str], int]:
    """{(entity, archetype): rows} of the file as Rerun's MCAP loader converts it."""
    rrd = tmp / f"{path.stem}.rrd"
    subprocess.run([rerun, "mcap", "convert", str(path), "-o", str(rrd)], check=True, capture_output=True, timeout=120)
    printed = subprocess.run(
        [rerun, "rrd", "print", str(rrd)], check=True, capture_output=True, text=True, timeout=120
    )
    rows: dict = collections.Counter()
    for line in printed.stdout.splitlines():
        match = CHUNK_LINE.match(line.strip())
        if match and not match.group(2).startswith("/__"):
            archetypes = {column.split(":")[0] for column in match.group(3).split()} - {"CoordinateFrame"}
            if archetypes - {"McapChannel", "McapSchema"}:  # the channel's own description is one row more
                (archetype,) = archetypes
                rows[match.group(2), archetype] += int(match.group(1))
    return rows


MICRO_STAGES = {
    "decode": lambda run, root: ["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(run)],
    "fit-depth": lambda run, root: ["fit-depth", "--run-dir", str(run), "--preset", "micro"],
    "depth": lambda run, root: ["depth", "--run-dir", str(run)],
    "fit-vae": lambda run, root: ["fit-vae", "--run-dir", str(run), "--preset", "micro", "--steps", "2"],
    "latents": lambda run, root: ["latents", "--run-dir", str(run)],
    "train": lambda run, root: ["train", "--run-dir", str(run), "--preset", "micro", "--threads", "1"],
    "denoise": lambda run, root: ["denoise", "--run-dir", str(run), "--steps", "4"],
    "refine": lambda run, root: ["refine", "--run-dir", str(run)],
}


def micro_mix_run(tmp: pathlib.Path, through: str, styles=("outdoor", "indoor"), extra: dict | None = None):
    """The default run's shape at micro size: small worlds of two styles (each its own waypoint spacing) decoded into
    one run, as `make pipeline` decodes the mix, and the micro stages after decode through `through`."""
    import dataclasses

    from swam_pipeline.world.layout import write_world
    from swam_pipeline.world.style import load_style

    sources = []
    for style in styles:
        world = small_world(test_trajectories=2, queries=3)
        world = dataclasses.replace(
            world,
            world=dataclasses.replace(load_style(style).world, camera=world.world.camera, frames_per_trajectory=12),
        )
        sources += ["--data-dir", str(write_world(tmp / f"synthetic_{style}", world, workers=1))]
    run = tmp / "run"
    return _micro_stages(
        run, ["decode", "--data", "synthetic", *sources, "--queries", "3", "--run-dir", str(run)], through, extra
    )


def small_world(test_trajectories: int = 1, queries: int = 2, height: int = 32):
    """The tests' synthetic world: three 12-frame training trajectories of 32-pixel-wide frames."""
    from swam_pipeline.world.config import CameraConfig, WorldConfig
    from swam_pipeline.world.layout import WorldDatasetConfig

    return WorldDatasetConfig(
        world=WorldConfig(camera=CameraConfig(width=32, height=height), frames_per_trajectory=12),
        train_trajectories=3,
        test_trajectories=test_trajectories,
        queries=queries,
    )


def random_latent_segments(lengths=(9,) * 6):
    """A latent cache in memory: one segment of each length (frames), micro-preset latents [4, 8, 8]."""
    import torch

    from swam_pipeline.model.data import LatentSegments

    generator = torch.Generator().manual_seed(0)
    offsets = [sum(lengths[:i]) for i in range(len(lengths))]
    count = len(lengths)
    return LatentSegments(
        ids=[f"s{i}" for i in range(count)],
        frame_rgb=torch.randn(sum(lengths), 4, 8, 8, generator=generator).half(),
        frame_depth=torch.randn(sum(lengths), 4, 8, 8, generator=generator).half(),
        frames=[torch.arange(o, o + n) for o, n in zip(offsets, lengths)],
        actions=[torch.rand(n - 1, 2, generator=generator) * 2 - 1 for n in lengths],
        goal_position=torch.randn(count, 2, generator=generator),
        spacing=torch.full((count,), 0.25),
        rgb_clips=None,
        depth_clips=None,
        start_stamps=list(range(count)),
    )


def micro_run(tmp: pathlib.Path, world, through: str, extra: dict | None = None) -> pathlib.Path:
    """A small synthetic world and the micro pipeline's stages through `through`; returns the run folder."""
    from swam_pipeline.world.layout import write_world

    root = write_world(tmp / "synthetic", world, workers=1)
    run = tmp / "run"
    return _micro_stages(run, MICRO_STAGES["decode"](run, root), through, extra)


def _micro_stages(run: pathlib.Path, decode: list[str], through: str, extra: dict | None) -> pathlib.Path:
    """`decode`, then the micro pipeline's stages on `run` through `through` (each with its `extra` arguments)."""
    from stages.cli import main

    for name, argv in MICRO_STAGES.items():
        command = (decode if name == "decode" else argv(run, None)) + (extra or {}).get(name, [])
        assert main(command) == 0, command
        if name == through:
            return run
    raise ValueError(f"no stage {through!r}")


# --- live processes on loopback (test_live, test_sim) ---

SWAM = [sys.executable, "-c", "import sys; from stages.cli import main; sys.exit(main())"]


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Bridge:
    """`swam live` in its own process; its stderr is collected line by line."""

    def __init__(self, run_dir, endpoint, record, *extra):
        self.lines: list[str] = []
        self.env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.process = subprocess.Popen(
            [
                *SWAM,
                "live",
                "--ckpt",
                str(run_dir / "ckpt"),
                "--listen",
                endpoint,
                "--record",
                str(record),
                "--threads",
                "1",
                *extra,
            ],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            text=True,
            env=self.env,
        )
        self._reader = threading.Thread(
            target=lambda: self.lines.extend(iter(self.process.stderr.readline, "")), daemon=True
        )
        self._reader.start()
        self.wait_for("ready:", 60)

    def wait_for(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            assert self.process.poll() is None or any(text in line for line in self.lines), "".join(self.lines)
            assert time.monotonic() < deadline, f"no {text!r} from swam live:\n{''.join(self.lines)}"
            time.sleep(0.05)

    def stop(self, sig=signal.SIGINT) -> int:
        self.process.send_signal(sig)
        code = self.process.wait(30)
        self._reader.join(5)
        return code
