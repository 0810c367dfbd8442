"""The per-frame and per-query stages under torchrun (2 CPU ranks, gloo): each rank its share, one merged output equal
to the single-process one."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, free_endpoint, micro_run, small_world
from stages.cli import main
from swam_pipeline.mcap_io import ChannelReader, part_files
from swam_pipeline.messages import depth_array

# Fields that hold measured time, never equal from run to run.
TIMING_FIELDS = {"denoise_seconds", "time_breakdown", "planning_latency_s"}


def _torchrun(*argv, env=None, check=True) -> subprocess.CompletedProcess:
    port = free_endpoint().rsplit(":", 1)[1]
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", port]
    result = subprocess.run(
        [*command, "-m", "stages.cli", *argv],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", **(env or {})},
        capture_output=True,
        text=True,
        timeout=600,
    )
    if check:
        assert result.returncode == 0, result.stderr[-3000:]
    return result


def _without_timing(message):
    for field in TIMING_FIELDS:
        if field in message.DESCRIPTOR.fields_by_name:
            message.ClearField(field)
    return message.SerializeToString()


def _same_messages(single, merged, close_topics=()):
    a, b = ChannelReader(single), ChannelReader(merged)
    assert a.topics() == b.topics()
    assert [m[:2] for m in a.metadata_records()] == [m[:2] for m in b.metadata_records()] or "baselines" in str(merged)
    for x, y in zip(a.messages(), b.messages(), strict=True):
        assert (x.channel.topic, x.log_time_ns) == (y.channel.topic, y.log_time_ns)
        if x.channel.topic in close_topics:
            # a batch of frames another rank's share composes otherwise: the same network, summed in another order
            np.testing.assert_allclose(depth_array(x.message), depth_array(y.message), atol=1e-5)
        else:
            assert _without_timing(x.message) == _without_timing(y.message), x.channel.topic


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    world = small_world(test_trajectories=2, queries=3)
    run = micro_run(tmp_path_factory.mktemp("shards"), world, "refine")
    assert main(["train", "--run-dir", str(run), "--preset", "micro", "--world-model", "--threads", "1"]) == 0
    return run


def _single_then_sharded(run, argv, output):
    """`swam <argv>` in one process (one thread, as each rank has), its output set aside, then under torchrun."""
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        assert main([*argv, "--force"]) == 0
    finally:
        del os.environ["OMP_NUM_THREADS"]
    single = run / f"single_{output}"
    shutil.move(run / output, single)
    result = _torchrun(*argv, "--force")
    assert "merged the 2 ranks' parts" in result.stderr
    assert (run / output).is_file() and part_files(run / output) == [run / output]  # the parts are gone
    return single, run / output, result


@pytest.mark.parametrize(
    "stage, output, close",
    [
        ("depth", "02_depth.mcap", ("/depth/image",)),
        ("latents", "03_latents.mcap", ()),
        ("denoise", "04_denoised.mcap", ()),
        ("refine", "05_plan.mcap", ()),
    ],
)
def test_a_stage_under_torchrun_writes_the_single_process_output(trained, stage, output, close, mcapcheck):
    argv = [stage, "--run-dir", str(trained)] + (["--steps", "4"] if stage == "denoise" else [])
    single, merged, _ = _single_then_sharded(trained, argv, output)
    _same_messages(single, merged, close)
    if stage == "latents":
        assert single.read_bytes() == merged.read_bytes()  # byte for byte: each frame is encoded alone
    mcapcheck(merged)


def test_baselines_under_torchrun_train_once_and_plan_each_ranks_queries(trained, mcapcheck):
    argv = ["baselines", "--run-dir", str(trained), "--preset", "micro", "--threads", "1"]
    single, merged, result = _single_then_sharded(trained, argv, "05_baselines.mcap")
    assert result.stderr.count("swam baselines: gnm: ") == 1  # rank 0 trained gnm; rank 1 planned with its weights
    _same_messages(single, merged)
    mcapcheck(merged)


def test_a_rank_that_dies_leaves_no_merged_file_and_a_rerun_redoes_only_its_part(trained, tmp_path):
    output, part = trained / "02_depth.mcap", trained / "02_depth.part-0-of-2.mcap"
    output.unlink(missing_ok=True)
    # rank 1 dies once rank 0 has written its part (and waits for it at the merge): torchrun then stops rank 0
    (tmp_path / "sitecustomize.py").write_text(
        "import os, pathlib, time\n"
        "if os.environ.get('RANK') == '1':\n"
        f"    part = pathlib.Path({str(part)!r})\n"
        "    for _ in range(1200):\n"
        "        if part.exists():\n"
        "            os._exit(3)\n"
        "        time.sleep(0.1)\n"
    )
    failed = _torchrun(
        "depth", "--run-dir", str(trained), check=False, env={"PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    )
    assert failed.returncode != 0 and not output.exists()
    assert part.is_file() and not (trained / "02_depth.part-1-of-2.mcap").exists()
    again = _torchrun("depth", "--run-dir", str(trained))
    assert f"{part} is complete from an earlier run: kept" in again.stderr
    assert output.is_file() and not part.exists()
