"""Every MCAP kind a stage writes, opened by a real viewer's own loader: Rerun's `rerun mcap convert` maps Foxglove's
protobuf schemas to its own types. The images, depth, poses, transforms and calibration must arrive as Rerun's
archetypes, every other message as Rerun's generic protobuf entity, each with the file's message count."""

import swam_pipeline  # noqa: F401

import collections
import subprocess

import pytest

from conftest import (
    RERUN_ARCHETYPES,
    ROOT,
    SWAM,
    Bridge,
    free_endpoint,
    micro_run,
    rerun_cli,
    rerun_entities,
    small_world,
)
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.mcap_io import ChannelReader


@pytest.fixture(scope="module")
def run_files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("viewer")
    run = micro_run(tmp, small_world(test_trajectories=2, queries=3), "refine")
    assert (
        main(["baselines", "--run-dir", str(run), "--preset", "micro", "--methods", "mean_path,gnm", "--seeds", "1"])
        == 0
    )
    assert main(["score", "--run-dir", str(run), "--no-diagnostics"]) == 0
    navigate = ["navigate", "--run-dir", str(run), "--data-dir", str(tmp / "synthetic"), "--bands", "4"]
    assert main([*navigate, "--episodes-per-band", "1", "--methods", "mean_path"]) == 0
    # a live session's recording: swam live planning the frames swam replay streams (07_sim holds 07_navigate's kinds)
    endpoint, record = free_endpoint(), tmp / "live.mcap"
    bridge = Bridge(run, endpoint, record)
    try:
        replay = [*SWAM, "replay", str(run / "01_decoded.mcap"), "--connect", endpoint, "--hz", "8"]
        subprocess.run(replay, cwd=ROOT, check=True, capture_output=True, timeout=120, env=bridge.env)
    finally:
        assert bridge.stop() == 0
    return sorted(run.glob("*.mcap")) + sorted(run.glob("*/*.mcap")) + [record]


def test_every_kind_of_run_file_arrives_in_rerun_as_the_right_entities(run_files, tmp_path):
    rerun = rerun_cli()
    if rerun is None:
        pytest.skip("Rerun is not installed (pip install 'swam-pipeline[viewer]')")
    names = {path.name for path in run_files}
    assert {"01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "04_denoised.mcap", "05_plan.mcap"} <= names
    assert {"05_baselines.mcap", "06_scores.mcap", "07_navigate.mcap", "train_log.mcap", "live.mcap"} <= names
    drawn = collections.Counter()
    for path in run_files:
        expected = {}
        for topic, count in ChannelReader(path).topics().items():
            schema = channels.lookup(topic).schema_name  # the registry: the one place a topic's type is named
            expected[topic, RERUN_ARCHETYPES.get(schema, schema)] = count
        converted = rerun_entities(rerun, path, tmp_path)
        assert dict(converted) == expected, path.name
        drawn.update(archetype for (_, archetype) in converted if archetype in RERUN_ARCHETYPES.values())
    assert set(drawn) == set(RERUN_ARCHETYPES.values())  # frames, depth, poses, plans, transforms and the camera


SCREENSHOT_TOOLS = ROOT / "tools" / "viewer" / "node_modules" / "puppeteer-core"


@pytest.fixture
def screenshots():
    """scripts/screenshots.py, where Rerun, node and the headless browser (make viewer-setup) are installed."""
    import shutil
    import sys

    if rerun_cli() is None or shutil.which("node") is None or not SCREENSHOT_TOOLS.is_dir():
        pytest.skip("the headless browser is not installed (make viewer-setup) or Rerun is missing")
    sys.path.insert(0, str(ROOT / "scripts"))
    import screenshots as module

    return module


def test_a_live_session_shows_in_rerun_s_web_viewer_and_a_file_whose_images_do_not_decode_fails(
    run_files, screenshots, tmp_path
):
    import json

    import numpy as np
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from swam_pipeline.mcap_io import ChannelWriter, to_timestamp
    from swam_pipeline.messages import depth_image

    bad = tmp_path / "bad_images.mcap"
    with ChannelWriter(bad) as writer:
        for i in range(4):
            stamp = 10**9 * (i + 1)
            image = CompressedImage(
                timestamp=to_timestamp(stamp), frame_id="camera", data=b"not a jpeg" * 20, format="jpeg"
            )
            writer.write(channels.CAMERA_IMAGE, image, stamp)
            writer.write(
                channels.CAMERA_DEPTH, depth_image(stamp, "camera", np.full((8, 8), 2.0 + i, np.float32)), stamp
            )
    live = next(path for path in run_files if path.name == "live.mcap")
    assert screenshots.main([str(live), str(bad), "--out", str(tmp_path / "shots")]) == 1  # one file failed
    good, failed = json.loads((tmp_path / "shots" / "checks.json").read_text())
    assert good["file"] == "live.mcap" and good["passed"] and good["timelines"], good
    assert {"/camera/image", "/camera/depth", "3D"} <= set(good["panels"]) and good["depth_ranges"]["/camera/depth"][
        1
    ] > 0
    assert (tmp_path / "shots" / "live.png").stat().st_size > 10_000
    assert not failed["passed"] and any("/camera/image" in problem for problem in failed["problems"])


def test_swam_view_lays_out_each_file_by_its_channels(run_files, tmp_path):
    if rerun_cli() is None:
        pytest.skip("Rerun is not installed (pip install 'swam-pipeline[viewer]')")
    from stages.view import prepare

    by_name = {path.name: path for path in run_files}
    (rrd,), rbl, plan = prepare(by_name["01_decoded.mcap"], tmp_path)
    assert rrd.stat().st_size > 0 and rbl.stat().st_size > 0
    assert plan.images == ("/camera/image", "/camera/depth") and plan.poses == ("/robot/pose",)
    low, high = plan.depth["/camera/depth"]
    assert low == 0 and 0 < high < 100  # metres: the far tail and +inf (no return) left out of the range
    assert "/tf" not in plan.table and "/episode" in plan.table
    _, _, plan = prepare(by_name["05_plan.mcap"], tmp_path)
    assert plan.depth == {"/plan/depth": (-1.0, 1.0)} and "/plan/depth_preview" not in plan.images
    assert set(plan.poses) == {"/plan/poses", "/plan/true_poses"}
    # the true frames beside the predicted ones: the decoded file's messages at the plan's stamps, one recording
    rrds, _, plan = prepare(by_name["05_plan.mcap"], tmp_path, [by_name["01_decoded.mcap"]])
    assert len(rrds) == 2 and {"/camera/image", "/plan/rgb", "/camera/depth", "/plan/depth"} <= set(plan.images)
    picked = ChannelReader(tmp_path / "beside" / "01_decoded.mcap")
    predicted = {r.log_time_ns for r in ChannelReader(by_name["05_plan.mcap"]).messages([channels.PLAN_RGB.topic])}
    true_frames = {r.log_time_ns for r in picked.messages([channels.CAMERA_IMAGE.topic])}
    assert true_frames and true_frames <= predicted and set(picked.topics()) == {"/camera/image", "/camera/depth"}
    # the scores' numbers as Rerun scalars: Rerun's loader keeps a protobuf message as one struct
    rrds, _, plan = prepare(by_name["06_scores.mcap"], tmp_path)
    assert plan.plots == ("scores",) and rrds[-1].name == "06_scores+plots.rrd" and rrds[-1].stat().st_size > 0


def test_a_large_file_is_shown_from_its_first_seconds_with_its_crcs(run_files, tmp_path):
    import sys

    sys.path.insert(0, str(ROOT / "scripts"))
    import screenshots

    decoded = next(path for path in run_files if path.name == "01_decoded.mcap")
    sliced = screenshots.first_seconds(decoded, tmp_path, 2.0)
    reader = ChannelReader(sliced)  # refuses a file without CRCs
    kept = list(reader.messages([channels.CAMERA_IMAGE.topic]))
    everything = list(ChannelReader(decoded).messages([channels.CAMERA_IMAGE.topic]))
    assert 0 < len(kept) < len(everything)
    assert [r.message.data for r in kept] == [r.message.data for r in everything[: len(kept)]]
    assert max(r.log_time_ns for r in kept) < everything[0].log_time_ns + 2_000_000_000
