"""Closed-loop navigation in the embedded world: the loop, its controller and its metrics."""

import dataclasses

import numpy as np
import torch
import pytest

from swam_pipeline.navigation import (
    ConstantPolicy,
    NavigationConfig,
    RouteOracle,
    arc_command,
    make_episodes,
    run_episode,
    summarize,
)
from swam_pipeline.world import CameraConfig, WorldConfig

WORLD = WorldConfig(camera=CameraConfig(width=32, height=32), frames_per_trajectory=20)
CONFIG = NavigationConfig(bands=(4, 8), episodes_per_band=3, seed=0)
SPACING = 0.25
SCENES = [11, 12, 13]


def test_the_arc_goes_through_its_target_within_the_robots_limits():
    for target in ([0.2, 0.0], [0.2, 0.1], [0.15, -0.12], [0.05, 0.2]):
        speed, yaw_rate = arc_command(np.array(target), 0.25, 100.0, 100.0)
        # the unicycle's pose after one step of this arc is the target
        t = 0.25
        if abs(yaw_rate) < 1e-9:
            end = np.array([speed * t, 0.0])
        else:
            end = np.array([speed / yaw_rate * np.sin(yaw_rate * t), speed / yaw_rate * (1 - np.cos(yaw_rate * t))])
        np.testing.assert_allclose(end, target, atol=1e-9)
    speed, yaw_rate = arc_command(np.array([3.0, 1.0]), 0.25, 1.2, 1.2)
    assert speed <= 1.2 + 1e-9 and abs(yaw_rate) <= 1.2 + 1e-9
    assert arc_command(np.array([-0.3, 0.1]), 0.25, 1.2, 1.2)[0] == 0.0  # behind: turn on the spot


def test_episodes_are_fixed_by_their_seed_and_lie_on_the_drive():
    first, again = make_episodes(SCENES, WORLD, CONFIG, "test"), make_episodes(SCENES, WORLD, CONFIG, "test")
    assert [e.id for e in first] == [e.id for e in again] and all(a.start == b.start for a, b in zip(first, again))
    assert len(first) == 6 and {e.band for e in first} == {4, 8}
    for episode in first:
        assert len(episode.route) == episode.band + 1
        np.testing.assert_allclose(episode.route[0], episode.start[:2])
        np.testing.assert_allclose(episode.route[-1], episode.goal[:2])
    # a smaller set is the first episodes of each band of a larger one, so a slow method can drive a subset
    fewer = make_episodes(SCENES, WORLD, dataclasses.replace(CONFIG, episodes_per_band=2), "test")
    assert [(e.id, e.start) for e in fewer] == [(e.id, e.start) for e in first if int(e.id[-3:]) < 2]


def test_the_oracle_reaches_the_goal_and_standing_still_does_not():
    episodes = make_episodes(SCENES, WORLD, CONFIG, "test")
    oracle = [run_episode(e, RouteOracle(SPACING), WORLD, CONFIG, SPACING) for e in episodes]
    still = [run_episode(e, ConstantPolicy(np.zeros((8, 2))), WORLD, CONFIG, SPACING) for e in episodes]
    assert sum(o.success for o in oracle) >= 5 and not any(o.collided for o in oracle)
    assert not any(o.success for o in still) and all(o.driven_m == 0.0 for o in still)
    assert all(o.steps == int(np.ceil(CONFIG.step_limit_factor * o.episode.band)) for o in still)  # ran to the limit
    summary = summarize(oracle + still)
    assert summary["all"]["episodes"] == 12 and set(summary["bands"]) == {"4", "8"}
    low, high = summary["all"]["success"]["ci95"]
    assert low <= summary["all"]["success"]["mean"] <= high
    for o in oracle:
        if o.success:
            assert 0.0 < o.spl <= 1.0 and o.final_distance_m <= CONFIG.success_radius_units * SPACING


def test_driving_into_an_obstacle_ends_the_episode_unless_contact_is_allowed():
    episodes = make_episodes(SCENES, WORLD, NavigationConfig(bands=(8,), episodes_per_band=6), "test")
    # full speed straight ahead, forever: where the route bends, sooner or later a post, a tree or a rock
    straight_on = ConstantPolicy(np.tile([[4.0, 0.0]], (8, 1)))
    config = NavigationConfig(bands=(8,), step_limit_factor=20.0)
    outcomes = [run_episode(e, straight_on, WORLD, config, SPACING) for e in episodes]
    hit = [o for o in outcomes if o.collided]
    assert hit and all(not o.success and o.steps < 160 for o in hit)
    allowed = run_episode(
        hit[0].episode,
        straight_on,
        WORLD,
        NavigationConfig(bands=(8,), step_limit_factor=20.0, allow_contact=True),
        SPACING,
    )
    assert not allowed.collided and allowed.steps >= hit[0].steps


@pytest.mark.parametrize("value", [np.nan, np.inf, 1e300, -100.0])
def test_a_plan_that_may_not_be_driven_is_refused_and_counted_and_the_robot_stands_still(value):
    from swam_pipeline.datasets.actions import plan_problem

    episode = make_episodes(SCENES, WORLD, CONFIG, "test")[0]
    outcome = run_episode(episode, ConstantPolicy(np.full((8, 2), value)), WORLD, CONFIG, SPACING)
    assert outcome.rejected_plans == outcome.steps > 0 and not outcome.plans
    assert np.isfinite(outcome.path).all() and np.allclose(outcome.path, outcome.path[0])
    assert plan_problem(np.full((8, 2), value)) is not None and plan_problem(np.ones((8, 2))) is None


def test_navigate_stage_drives_every_method_and_writes_a_checked_recording(tmp_path, mcapcheck):
    import json

    from conftest import micro_run
    from stages.cli import main
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.world.layout import WorldDatasetConfig

    world = WorldDatasetConfig(world=WORLD, train_trajectories=4, test_trajectories=2, queries=3)
    run = micro_run(tmp_path, world, "train")
    assert main(["train", "--run-dir", str(run), "--preset", "micro", "--world-model", "--threads", "1"]) == 0
    assert (
        main(
            [
                "baselines",
                "--run-dir",
                str(run),
                "--preset",
                "micro",
                "--methods",
                "mean_path,gnm,nomad,nwm_nomad,nwm_cem,condition_encoder_only",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    argv = [
        "navigate",
        "--run-dir",
        str(run),
        "--data-dir",
        str(tmp_path / "synthetic"),
        "--methods",
        "oracle,mean_path,gnm,nomad,swam,nwm_nomad_x16,nwm_cem,condition_encoder_only",
        "--bands",
        "4,8",
        "--episodes-per-band",
        "2",
        "--threads",
        "1",
    ]
    assert main(argv) == 0
    document = json.loads((run / "navigate.json").read_text())
    assert set(document["methods"]) == {
        *("oracle", "mean_path", "gnm", "nomad", "swam", "nwm_nomad_x16", "nwm_cem", "condition_encoder_only")
    }
    for summary in document["methods"].values():
        assert summary["all"]["episodes"] == 4 and set(summary["bands"]) == {"4", "8"}
        assert {"success", "spl", "final_distance_m", "collisions", "steps", "planning_s_per_step"} <= set(
            summary["all"]
        )
    assert document["methods"]["oracle"]["all"]["success"]["mean"] >= 0.75
    assert len(document["episodes"]) == 8 * 4
    reader = ChannelReader(run / "07_navigate.mcap")
    topics = reader.topics()
    assert topics["/navigate/outcome"] == 32 and topics["/navigate/goal"] == 32 and topics["/navigate/scene"] == 32
    assert 32 < topics["/camera/image"] < topics["/robot/pose"]  # a frame per plan, a pose per step and the last
    mcapcheck(run / "07_navigate.mcap")
    # the report's closed-loop table and driven-path figure, from navigate.json alone
    from swam_pipeline.evaluation.figures import plot_closed_loop
    from swam_pipeline.evaluation.report import closed_loop_lines

    figure = document["figure"]
    assert [item["band"] for item in figure] == [4, 8] and set(figure[0]["paths"]) == set(document["methods"])
    assert (tmp_path / plot_closed_loop(figure, tmp_path)).stat().st_size > 10_000
    lines = closed_loop_lines({"runs": {"in process": document}, "figure": figure}, "report/closed_loop.png")
    assert any(line.startswith("| oracle | in process | 4 | ") for line in lines)
    assert lines[-1] == "![driven paths over the scene map](report/closed_loop.png)"
    assert main(argv) == 0  # up to date: nothing is driven again
    with pytest.raises(SystemExit):
        main([*argv[:-2], "--bands", "0"])

    # docs/navigation.md, "From Python": the stage's first swam episode, driven again
    from swam_pipeline.navigation import (
        TrainedFolders,
        episode_world,
        load_episode_set,
        run_episode,
        trained_policies,
    )

    config = NavigationConfig(bands=(4, 8), episodes_per_band=2)
    episodes = load_episode_set(run / "01_decoded.mcap", tmp_path / "synthetic", "test", config)
    folders = TrainedFolders(run / "ckpt", run / "baselines", run / "world_model")
    policy = trained_policies(["swam"], folders, episodes.spacing)["swam"]
    episode = episodes.episodes[0]
    world = episode_world(episodes.world, config)
    outcome = run_episode(episode, policy, world, config, episodes.spacing, episodes.scenes[episode.scene_seed])
    first = next(e for e in document["episodes"] if e["method"] == "swam")
    assert (episode.id, outcome.success, outcome.steps) == (first["episode"], first["success"], first["steps"])
    assert outcome.final_distance_m == pytest.approx(first["final_distance_m"])

    # the condition encoder alone drives from frames as it plans test from the latent cache
    from swam_pipeline import channels
    from swam_pipeline.baselines.condition_regressor import ConditionRegressor
    from swam_pipeline.baselines.pretrained import load_baseline
    from swam_pipeline.frames import frames_at
    from swam_pipeline.model.data import load_segments

    queries = load_segments(ChannelReader(run / "03_latents.mcap"), "test")
    regressor = load_baseline(ConditionRegressor, run / "baselines" / "condition_encoder_only")
    cached = regressor.plan(queries.batch(torch.tensor([0]), regressor.device))[0]
    start, goal = frames_at(
        ChannelReader(run / "01_decoded.mcap"),
        channels.CAMERA_IMAGE,
        [queries.frame_stamps[0][0], queries.frame_stamps[0][-1]],
    )
    driven = trained_policies(["condition_encoder_only"], folders, episodes.spacing)["condition_encoder_only"]
    assert np.abs(driven(start, goal) - cached).max() < 1e-4

    # NWM+NoMaD drives with the candidate temperature chosen on val, and is refused without one
    import shutil

    from swam_pipeline.errors import InputError

    copied = shutil.copytree(run / "baselines", tmp_path / "baselines_copy")
    report_file = copied / "nomad" / "train_report.json"
    trained = json.loads(report_file.read_text())
    assert "candidate_temperature" in trained
    report_file.write_text(json.dumps({k: v for k, v in trained.items() if k != "candidate_temperature"}))
    with pytest.raises(InputError, match="no candidate temperature chosen on val"):
        trained_policies(["nwm_nomad_x16"], dataclasses.replace(folders, baselines=copied), episodes.spacing)


def test_a_world_without_its_manifest_is_refused_by_name(tmp_path):
    from swam_pipeline.errors import InputError
    from swam_pipeline.world.layout import read_manifest

    with pytest.raises(InputError, match="world.json"):
        read_manifest(tmp_path)
    (tmp_path / "world.json").write_text('{"format": 1, "config": {"world": {"camera": {}, "no_such_field": 1}}}')
    with pytest.raises(InputError, match="not a world manifest"):
        read_manifest(tmp_path)


def test_the_report_takes_navigate_and_sim_summaries_and_refuses_a_damaged_one(tmp_path):
    import json

    from stages.closed_loop import closed_loop_summary
    from swam_pipeline.errors import InputError
    from swam_pipeline.evaluation.report import closed_loop_lines

    def result(success):
        value = lambda mean: {"mean": mean, "ci95": [mean, mean]}  # noqa: E731
        overall = {"episodes": 10, "success": value(success), "spl": value(success / 2), "final_distance_m": value(1)}
        return {"all": {**overall, "collisions": value(0.1), "planning_s_per_step": 0.2}, "bands": {}}

    assert closed_loop_summary(tmp_path) is None
    navigation = {"success_radius_units": 1.0, "step_limit_factor": 3.0}
    summary = {"split": "test", "config": {"navigation": navigation}, "methods": {"swam": result(0.4)}}
    (tmp_path / "navigate.json").write_text(json.dumps(summary))
    (tmp_path / "navigate_subset.json").write_text(json.dumps(summary))
    sim = {**summary, "config": {"navigation": navigation, "clock": "realtime"}, "complete": False}
    (tmp_path / "sim.json").write_text(json.dumps(sim))
    assert list(closed_loop_summary(tmp_path)["runs"]) == [
        "in process",
        "in process (subset)",
        "zenoh, realtime, incomplete",
    ]
    # make seeds' models on the same episodes give the spread over training runs
    for k, value in (("1", 0.3), ("2", 0.5)):
        (tmp_path / "seeds" / k).mkdir(parents=True)
        (tmp_path / "seeds" / k / "navigate.json").write_text(
            json.dumps({**summary, "methods": {"swam": result(value)}})
        )
    closed_loop = closed_loop_summary(tmp_path)
    runs = closed_loop["runs"]["in process"]["training_runs"]
    assert {k: v["success"] for k, v in runs["swam"].items()} == {"0": 0.4, "1": 0.3, "2": 0.5}
    lines = closed_loop_lines(closed_loop, None)
    assert "| swam | 3 | 0.40 ± 0.10 | 0.20 ± 0.05 | 0.40, 0.30, 0.50 |" in lines
    assert sum(line.startswith("| swam | ") for line in lines) == 4  # three loops' rows and the spread's
    (tmp_path / "sim.json").write_text('{"split": "test"')
    with pytest.raises(InputError, match="sim.json: not a closed-loop summary"):
        closed_loop_summary(tmp_path)
