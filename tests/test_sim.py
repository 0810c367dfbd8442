"""The embedded world's robot over zenoh (`swam sim`) driven by the live bridge, scored as `swam navigate` scores."""

import swam_pipeline  # noqa: F401

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
import zenoh

from conftest import ROOT, SWAM, Bridge, free_endpoint, micro_run
from swam_pipeline.live import LiveBridge, zenoh_config
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.navigation import NavigationConfig, load_episode_set, run_episode
from swam_pipeline.planner import Planner
from swam_pipeline.ros2 import Ros2Layout, Ros2Topics
from swam_pipeline.sim import SimOptions, SimulatedRobot
from swam_pipeline.world import CameraConfig, WorldConfig
from swam_pipeline.world.layout import WorldDatasetConfig

WORLD = WorldDatasetConfig(
    world=WorldConfig(camera=CameraConfig(width=32, height=32), frames_per_trajectory=20),
    train_trajectories=4,
    test_trajectories=2,
    queries=3,
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return micro_run(tmp_path_factory.mktemp("sim"), WORLD, "train")


def sim(run_dir, endpoint, *extra) -> subprocess.Popen:
    return subprocess.Popen(
        [
            *SWAM,
            "sim",
            "--run-dir",
            str(run_dir),
            "--data-dir",
            str(run_dir.parent / "synthetic"),
            "--connect",
            endpoint,
            *extra,
        ],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


@pytest.mark.parametrize("ros2", [None, "rmw_zenoh"])
def test_lockstep_over_zenoh_drives_exactly_the_in_process_episodes(run_dir, ros2):
    config = NavigationConfig(bands=(4, 8), episodes_per_band=2, seed=3)
    episodes = load_episode_set(run_dir / "01_decoded.mcap", run_dir.parent / "synthetic", "test", config)
    planner = Planner.from_pretrained(run_dir / "ckpt")
    endpoint = free_endpoint()
    planner_side = zenoh.open(zenoh_config(listen=[endpoint]))
    robot_side = zenoh.open(zenoh_config(connect=[endpoint]))
    # over ROS 2 the frames travel as sensor_msgs/CompressedImage and the plans as nav_msgs/Path, in metres
    topics = (lambda: Ros2Topics(Ros2Layout(ros2))) if ros2 else (lambda: None)
    bridge = LiveBridge(planner_side, planner, None, seed=0, log=lambda text: None, ros2=topics())
    options = SimOptions(clock="lockstep", image_format="png", plan_timeout_s=30)
    robot = SimulatedRobot(robot_side, options, ros2=topics())
    try:
        deadline = time.monotonic() + 10
        while not robot.planner_listening() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # the bridge's plan publisher and the robot's plan subscriber find each other too
        # the bridge estimates each frame's depth alone (the goal's once); batch size moves conv numerics a little
        depth = lambda rgb: planner.depth_backend.estimate(rgb[None])[0] if planner.model.config.use_depth else None
        policy = lambda frame, goal: (
            planner.plan(frame, goal, depth(frame), depth(goal), seed=0, decode_frames=False).waypoints_units
        )
        for episode in episodes.episodes:
            scene = episodes.scenes[episode.scene_seed]
            over = robot.run_episode(episode, episodes.world, config, episodes.spacing, scene)
            here = run_episode(episode, policy, episodes.world, config, episodes.spacing, scene)
            assert (over.steps, over.success, over.collided) == (here.steps, here.success, here.collided)
            np.testing.assert_allclose(over.path, here.path, atol=1e-9)
            assert len(over.plans) == len(here.plans) and over.plan_steps == here.plan_steps
            for a, b in zip(over.plans, here.plans):
                np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-5)  # the plan travels as float32
        assert robot.stats.steps_without_plan == 0 and robot.stats.rejected == 0
    finally:
        robot.close()
        bridge.close()
        robot_side.close()
        planner_side.close()


def test_swam_sim_with_swam_live_completes_its_episodes_on_loopback(run_dir, tmp_path, mcapcheck):
    endpoint = free_endpoint()
    bridge = Bridge(run_dir, endpoint, tmp_path / "live.mcap")
    try:
        process = sim(run_dir, endpoint, "--bands", "4", "--episodes-per-band", "2", "--label", "swam_live")
        _, err = process.communicate(timeout=180)
        assert process.returncode == 0, err
    finally:
        assert bridge.stop() == 0
    document = json.loads((run_dir / "sim.json").read_text())
    assert document["complete"] and document["config"]["clock"] == "realtime"
    summary = document["methods"]["swam_live"]["all"]
    assert summary["episodes"] == 2 and len(document["episodes"]) == 2
    assert document["loop"]["plans"] > 0 and document["loop"]["rejected"] == 0
    topics = ChannelReader(run_dir / "07_sim.mcap").topics()
    assert topics["/navigate/outcome"] == 2 and topics["/camera/image"] >= 2
    mcapcheck(run_dir / "07_sim.mcap")


def test_swam_sim_drives_through_swam_live_over_the_ros2_bridge_layout(run_dir, tmp_path, mcapcheck):
    endpoint, flags = free_endpoint(), ["--ros2", "bridge", "--camera-topic", "/front/image/compressed"]
    bridge = Bridge(run_dir, endpoint, tmp_path / "live.mcap", *flags)
    try:
        process = sim(run_dir, endpoint, "--bands", "4", "--episodes-per-band", "2", "--tag", "ros2", *flags)
        _, err = process.communicate(timeout=180)
        assert process.returncode == 0, err
        assert "waiting for a planner on front/image/compressed" in err
    finally:
        assert bridge.stop() == 0
    log = "".join(bridge.lines)
    assert "subscribed to front/image/compressed, goal/image/compressed" in log
    assert "swam/plan, swam/next_waypoint" in log
    document = json.loads((run_dir / "sim_ros2.json").read_text())
    assert document["complete"] and document["config"]["ros2"] == "bridge"
    assert document["methods"]["live"]["all"]["episodes"] == 2
    assert document["loop"]["plans"] > 0 and document["loop"]["rejected"] == 0
    mcapcheck(tmp_path / "live.mcap")  # the ROS 2 messages themselves too (/ros2/*: ros2msg schemas, cdr)


def test_swam_sim_stops_cleanly_on_sigint_and_keeps_the_finished_episodes(run_dir, tmp_path):
    endpoint = free_endpoint()
    bridge = Bridge(run_dir, endpoint, tmp_path / "live.mcap")
    try:
        process = sim(run_dir, endpoint, "--bands", "8", "--episodes-per-band", "20", "--no-frames")
        lines = []
        deadline = time.monotonic() + 120
        while not any("driving" in line for line in lines):
            assert process.poll() is None and time.monotonic() < deadline, "".join(lines)
            lines.append(process.stderr.readline())
        time.sleep(4.0)  # a few episodes of 8 frames at 4 Hz
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
        assert process.returncode == 130, err
        assert "stopped after" in err
    finally:
        bridge.stop()
    document = json.loads((run_dir / "sim.json").read_text())
    assert not document["complete"] and len(document["episodes"]) < 20
    assert ChannelReader(run_dir / "07_sim.mcap").topics().get("/navigate/outcome", 0) == len(document["episodes"])


def test_swam_sim_without_a_planner_says_what_to_start(run_dir):
    process = sim(run_dir, free_endpoint(), "--wait", "1")
    _, err = process.communicate(timeout=120)
    assert process.returncode == 2
    assert "no planner subscribed to swam/camera/image within 1 s: start `swam live --ckpt" in err
    assert len(err.strip().splitlines()) <= 3
