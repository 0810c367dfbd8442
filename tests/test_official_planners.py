"""The released GNM, ViNT, NoMaD and NWM's CDiT planning a micro run's queries through `swam baselines
--official-weights`.

No released file is at hand here, so the folder holds our classes' deterministic weights saved as the reference code
saves them (GNM and ViNT pickled modules under "model", NoMaD a plain state dict, the CDiT a training checkpoint with
its weights under "ema", the VAE in diffusers layout): what is tested is the path a real file takes, from reading it
without running it to the rows of the report. The CDiT is CDiT-S/2 on 64-pixel frames (the file's shapes say so) and
the VAE a narrow one of sd-vae-ft-ema's layout, at 2 denoising steps a frame, so that NWM's planners run in seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

import numpy as np
import pytest
import torch

from conftest import micro_run, small_world
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.baselines import load_planning_set
from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.official import CDiT, GNM, NoMaD, ViNT
from swam_pipeline.baselines.official.deterministic import fill_deterministic, quiet_output, small_sd_vae
from swam_pipeline.baselines.official.planners import (
    ReleasedPolicy,
    context_rows,
    extended_to_horizon,
    load_released_model,
)
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader

FIXTURES = pathlib.Path(__file__).parent / "fixtures"
NWM_ROWS = {f"nwm_nomad_x{n}_released" for n in (2, 4, 8, 16)} | {"nwm_cem_released"}
POLICY_ROWS = {"gnm_released", "vint_released", "nomad_released"}
RECIPE_ROWS = {"gnm_recipe", "vint_recipe", "nomad_recipe"}


def write_released_folder(folder):
    folder.mkdir()
    torch.save({"model": fill_deterministic(GNM()), "epoch": 29}, folder / "gnm_large.pth")
    torch.save({"model": torch.nn.DataParallel(fill_deterministic(ViNT())), "epoch": 99}, folder / "vint.pth")
    torch.save(fill_deterministic(NoMaD()).state_dict(), folder / "nomad.pth")
    cdit = quiet_output(fill_deterministic(CDiT.from_size("CDiT-S/2", context_size=4, input_size=8)))
    checkpoint = {"model": {}, "ema": cdit.state_dict(), "opt": {}, "args": argparse.Namespace(lr=8e-5), "epoch": 3}
    torch.save(checkpoint, folder / "cdit_xl_100000.pth.tar")
    small_sd_vae().save_pretrained(folder / "sd-vae-ft-ema")
    return folder


@pytest.fixture(scope="module")
def released(tmp_path_factory):
    """A micro run planned by the released policies (3 queries, 2 sampling seeds) and the recipes' models."""
    root = tmp_path_factory.mktemp("released")
    run = micro_run(root, small_world(test_trajectories=2, queries=3), "refine")
    weights = write_released_folder(root / "weights")
    command = ["baselines", "--run-dir", str(run), "--methods", "mean_path", "--official-weights", str(weights)]
    recipe = ["--official-train", "gnm,vint,nomad", "--official-train-steps", "3", "--official-train-batch", "4"]
    assert main([*command, *recipe, "--preset", "micro", "--seeds", "2", "--threads", "1"]) == 0
    assert main(["score", "--run-dir", str(run), "--no-diagnostics"]) == 0
    return run, weights


@pytest.fixture(scope="module")
def released_world(tmp_path_factory, released):
    """A micro run of one query planned by NWM's planners with the released CDiT (asked for by name), at 1 denoising
    step a frame and 5 CEM samples: 16 and 15 rollouts of 8 frames."""
    _, weights = released
    root = tmp_path_factory.mktemp("released_world")
    run = micro_run(root, small_world(test_trajectories=1, queries=1), "refine")
    command = ["baselines", "--run-dir", str(run), "--methods", "mean_path", "--official-weights", str(weights)]
    nwm = ["--official", "nwm_nomad,nwm_cem", "--official-diffusion-steps", "1", "--official-cem-samples", "5"]
    assert main([*command, *nwm, "--preset", "micro", "--seeds", "1", "--threads", "1"]) == 0
    assert main(["score", "--run-dir", str(run), "--no-diagnostics"]) == 0
    return run


def planned(run) -> dict[str, list]:
    """method -> its plans in the run's 05_baselines.mcap, each checked to be 8 finite waypoints."""
    by_method = {}
    for record in ChannelReader(run / "05_baselines.mcap").messages([channels.PLAN.topic]):
        waypoints = np.array([[p.x, p.y] for p in record.message.waypoints_units])
        assert waypoints.shape == (8, 2) and np.isfinite(waypoints).all()
        by_method.setdefault(record.message.method, []).append(record.message)
    return by_method


def test_every_released_model_plans_every_query_and_is_scored(released, released_world):
    run, _ = released
    by_method = planned(run)
    assert set(by_method) == {"mean_path", *RECIPE_ROWS, *POLICY_ROWS}
    assert len(by_method["gnm_released"]) == len(by_method["vint_released"]) == 3  # deterministic: one run
    assert len(by_method["nomad_released"]) == 3 * 2  # a query a seed
    assert len(by_method["nomad_recipe"]) == 3 * 2 and len(by_method["gnm_recipe"]) == 3
    scores = json.loads((run / "scores.json").read_text())["methods"]
    assert POLICY_ROWS | RECIPE_ROWS <= set(scores)
    assert scores["nomad_released"]["seeds"] == [0, 1]
    report = (run / "report.md").read_text()
    for row in POLICY_ROWS | RECIPE_ROWS:
        assert f"| {row} |" in report
    world_plans = planned(released_world)
    assert set(world_plans) == {"mean_path", *NWM_ROWS} and all(len(world_plans[m]) == 1 for m in NWM_ROWS)
    world_scores = json.loads((released_world / "scores.json").read_text())
    assert NWM_ROWS <= set(world_scores["methods"])
    run_info = world_scores["run"]
    assert "CDiT (12 blocks of 384, 64 px, context 4)" in run_info["released_world_model"]
    assert "1 denoising step a frame" in run_info["released_world_model"]
    assert "5 samples, top 5" in run_info["nwm_cem_released"]  # no NWM prior for this world: said so
    assert "the training paths' straight-line prior" in run_info["nwm_cem_released"]
    world_report = (released_world / "report.md").read_text()
    for row in NWM_ROWS:
        assert f"| {row} |" in world_report


def test_a_released_policy_reads_its_context_from_the_episode(released):
    """Context rows end at the start frame, oldest first, and repeat the episode's first frame before it; the plan
    changes when the context does (GNM reads its 6 frames, not the start frame alone)."""
    run, weights = released
    from swam_pipeline.mcap_io import ChannelReader as Reader

    queries = load_planning_set(Reader(run / "01_decoded.mcap"), "test", (64, 85))
    for row in range(len(queries)):
        rows = context_rows(queries, row, 5)
        assert rows[-1] == queries.start_rows[row] and (np.diff(rows) >= 0).all()
        assert rows[0] >= queries.first_rows[row]
    policy = ReleasedPolicy("gnm", load_released_model("gnm", weights))
    planned = policy.plan(queries, 0)
    queries.first_rows = queries.start_rows.copy()  # as if every query started its episode
    assert not np.allclose(policy.plan(queries, 0), planned)


def test_five_waypoints_continue_their_last_step_to_eight():
    five = np.array([[1.0, 0.0], [2.0, 0.5], [3.0, 1.0], [4.0, 1.5], [5.0, 2.0]])
    eight = extended_to_horizon(five)
    assert eight.shape == (8, 2)
    np.testing.assert_allclose(eight[5:], [[6.0, 2.5], [7.0, 3.0], [8.0, 3.5]])


def test_a_missing_released_file_says_which_and_where(released, tmp_path, capsys):
    with pytest.raises(InputError, match=r"no released vint checkpoint: put vint.pth here \(https://drive.google.com"):
        load_released_model("vint", tmp_path)
    run, _ = released
    before = (run / "05_baselines.mcap").read_bytes()
    command = ["baselines", "--run-dir", str(run), "--methods", "mean_path", "--official-weights", str(tmp_path)]
    assert main([*command, "--official", "nomad", "--force"]) != 0
    assert f"{tmp_path}: no released nomad checkpoint: put nomad.pth here" in capsys.readouterr().err
    assert (run / "05_baselines.mcap").read_bytes() == before  # refused before anything was replaced


def test_a_missing_world_model_file_says_which_and_where(tmp_path):
    from swam_pipeline.baselines.official.world import official_files

    with pytest.raises(InputError, match=r"sd-vae-ft-ema: no VAE: put stabilityai/sd-vae-ft-ema here in diffusers"):
        official_files(["nwm_cem"], tmp_path)
    small_sd_vae().save_pretrained(tmp_path / "sd-vae-ft-ema")
    with pytest.raises(InputError, match=r"put cdit_xl_100000.pth.tar here \(https://huggingface.co/facebook/nwm"):
        official_files(["nwm_cem"], tmp_path)
    torch.save({"ema": {}}, tmp_path / "cdit_xl_100000.pth.tar")
    with pytest.raises(InputError, match=r"no released nomad checkpoint: put nomad.pth here"):
        official_files(["nwm_nomad"], tmp_path)  # NoMaD's candidates need NoMaD


def test_a_cdit_is_sized_from_its_file_and_one_of_no_released_size_is_refused(tmp_path):
    from swam_pipeline.baselines.official.world import cdit_for_weights

    with torch.device("meta"):  # the shapes are what is read
        small = CDiT.from_size("CDiT-B/2", context_size=4, input_size=8)
        other = CDiT(input_size=8, hidden_size=96, depth=2, num_heads=2)
    sized = cdit_for_weights(small.state_dict(), tmp_path / "b.pth.tar")
    assert (sized.config.depth, sized.config.hidden_size, sized.config.num_heads) == (12, 768, 12)
    assert (sized.config.input_size, sized.config.context_size) == (8, 4)
    with pytest.raises(InputError, match=r"odd.pth.tar: a CDiT of 2 blocks of width 96 is none of NWM's sizes"):
        cdit_for_weights(other.state_dict(), tmp_path / "odd.pth.tar")


@pytest.mark.parametrize("name, build", [("gnm", GNM), ("vint", ViNT), ("nomad", NoMaD)])
def test_a_released_architecture_trained_by_its_recipe_is_saved_in_the_released_layout(released, name, build):
    """<name>_recipe: the released architecture trained on the run by its config file's recipe (a trial's 3 steps of
    4), saved in its released file's layout, so --official-weights reads it back strictly; the recipe is the one the
    config file states (tests/fixtures/official_recipes.json, made from visualnav-transformer's train/config)."""
    from swam_pipeline.baselines.official.recipes import RELEASED_RECIPES

    run, _ = released
    folder = run / "baselines" / f"{name}_recipe"
    report = json.loads((folder / "train_report.json").read_text())
    assert report["steps"] == 3 and report["batch_size"] == 4 and np.isfinite(report["final_loss"])
    assert report["released_recipe"]["recipe"] == f"visualnav-transformer train/config/{name}.yaml"
    stated = json.loads((FIXTURES / "official_recipes.json").read_text())[name]
    ours = dataclasses.asdict(RELEASED_RECIPES[name])
    assert {key: ours[key] for key in stated} == {**stated, "action_range": tuple(stated["action_range"])}
    trained = load_released_model(name, folder).state_dict()
    torch.manual_seed(0)  # the recipe's seed: the weights it started from
    initial = build().state_dict()
    assert any(not torch.equal(trained[key], initial[key]) for key in initial)


def tiny_training_set(start_rows=(4, 9), goal_rows=(6, 11), ids=("e/4", "f/9")) -> PlanningSet:
    """Segments of noise frames at 96x96 with random paths and headings."""
    rng = np.random.default_rng(0)
    count = len(ids)
    return PlanningSet(
        ids=list(ids),
        start_ns=np.zeros(count, np.int64),
        frames=rng.integers(0, 256, (17, 96, 96, 3), dtype=np.uint8),
        start_rows=np.array(start_rows),
        goal_rows=np.array(goal_rows),
        waypoints=rng.normal(size=(count, 8, 2)),
        spacing=np.ones(count),
        first_rows=np.zeros(count, np.int64),
        headings=rng.normal(size=(count, 8)),
    )


def test_gnm_and_vint_learn_the_next_waypoints_with_their_headings_whatever_the_goal():
    """The label of every goal from one start is the plain segment's first 5 waypoints with (cos, sin) of their
    headings; a prediction equal to it leaves the distance loss alone, and goals outside the action range (2, 10)
    are not in the action loss."""
    from swam_pipeline.baselines.official.recipes import RELEASED_RECIPES, visualnav_loss

    data = tiny_training_set((4, 4, 4), (12, 9, 16), ("e/4", "e/4@5", "e/4@12"))
    heading, waypoints = data.headings[0, :5], data.waypoints[0, :5]
    label = torch.tensor(np.concatenate([waypoints, np.cos(heading)[:, None], np.sin(heading)[:, None]], -1)).float()

    class Echo(torch.nn.Module):
        config = GNM().config

        def __init__(self, offset: float):
            super().__init__()
            self.weight, self.offset = torch.nn.Parameter(torch.zeros(1)), offset

        def forward(self, context, goal):
            return torch.zeros(len(context), 1), (label + self.offset).expand(len(context), -1, -1) + self.weight

    recipe = RELEASED_RECIPES["gnm"]
    rows = np.array([0, 1, 2])
    exact = visualnav_loss(Echo(0.0), recipe, data)(None, None, rows, torch.Generator())
    distances = torch.tensor([8.0, 5.0, 12.0])
    assert exact.item() == pytest.approx(recipe.alpha * 1e-2 * float((distances**2).mean()), rel=1e-6)
    off = visualnav_loss(Echo(1.0), recipe, data)(None, None, rows, torch.Generator())
    # the action loss: 1 for the two goals inside (2, 10), none for the goal 12 frames ahead, over 2/3 + 1e-2
    assert (off - exact).item() == pytest.approx((1 - recipe.alpha) * (2 / 3) / (2 / 3 + 1e-2), rel=1e-5)


def test_nomad_loss_masks_the_goal_at_its_rate():
    """The recipe's loss: with goal_mask_prob 1 the distance head gets no gradient (every goal masked), with 0 it
    does."""
    import dataclasses

    from swam_pipeline.baselines.official.recipes import RELEASED_RECIPES, nomad_loss, nomad_noise_scheduler

    data = tiny_training_set()
    model = NoMaD()
    for probability, expect_gradient in ((1.0, False), (0.0, True)):
        model.zero_grad()
        recipe = dataclasses.replace(RELEASED_RECIPES["nomad"], goal_mask_prob=probability, alpha=0.5)
        loss = nomad_loss(model, nomad_noise_scheduler(model), recipe, data)(
            None, None, np.array([0, 1]), torch.Generator()
        )
        loss.backward()
        gradient = model.dist_pred_net.network[0].weight.grad
        assert torch.isfinite(loss) and (gradient is not None and gradient.abs().sum() > 0) == expect_gradient


def test_training_segments_carry_each_waypoints_heading(released):
    """GNM's and ViNT's labels: a segment's headings are the recorded yaw at its waypoints less the start's; a
    rescaled goal's are the yaw between frames at its 8 equal steps of time."""
    from swam_pipeline.frames import read_episode_frames

    run, _ = released
    decoded = ChannelReader(run / "01_decoded.mcap")
    data = load_planning_set(decoded, "train", (64, 85), goal_steps=(5,), with_headings=True)
    episodes = [e for e in decoded.episodes() if e.split == "train"]
    yaw = {f.episode.name: (f, np.unwrap(f.yaw)) for f in read_episode_frames(decoded, None, episodes)}
    checked = {"plain": 0, "rescaled": 0}
    for row, segment in enumerate(data.segments):
        frames, unwrapped = yaw[segment.episode]
        start = frames.index_of(segment.start_index)
        if "@" in data.ids[row]:
            times = np.arange(1, 9) * 5 / 8
            expected = np.interp(times, np.arange(6), unwrapped[start : start + 6]) - unwrapped[start]
            checked["rescaled"] += 1
        else:
            expected = unwrapped[start + 1 : start + 9] - unwrapped[start]
            checked["plain"] += 1
        np.testing.assert_allclose(data.headings[row], expected, atol=1e-9)
    assert checked["plain"] > 0 and checked["rescaled"] > 0
