"""The released GNM, ViNT and NoMaD planning a micro run's queries through `swam baselines --official-weights`.

No released file is at hand here, so the folder holds our classes' deterministic weights saved as the reference code
saves them (GNM and ViNT pickled modules under "model", NoMaD a plain state dict): what is tested is the path a real
file takes, from reading it without running it to the rows of the report.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from conftest import micro_run, small_world
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.baselines import load_planning_set
from swam_pipeline.baselines.official import GNM, NoMaD, ViNT
from swam_pipeline.baselines.official.deterministic import fill_deterministic
from swam_pipeline.baselines.official.planners import (
    ReleasedPolicy,
    context_rows,
    extended_to_horizon,
    load_released_model,
)
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader

RELEASED_ROWS = {"gnm_released", "vint_released", "nomad_released"}


def write_released_folder(folder):
    folder.mkdir()
    torch.save({"model": fill_deterministic(GNM()), "epoch": 29}, folder / "gnm_large.pth")
    torch.save({"model": torch.nn.DataParallel(fill_deterministic(ViNT())), "epoch": 99}, folder / "vint.pth")
    torch.save(fill_deterministic(NoMaD()).state_dict(), folder / "nomad.pth")
    return folder


@pytest.fixture(scope="module")
def released(tmp_path_factory):
    root = tmp_path_factory.mktemp("released")
    run = micro_run(root, small_world(test_trajectories=2, queries=3), "refine")
    weights = write_released_folder(root / "weights")
    command = ["baselines", "--run-dir", str(run), "--methods", "mean_path", "--official-weights", str(weights)]
    assert main([*command, "--preset", "micro", "--seeds", "2", "--threads", "1"]) == 0
    assert main(["score", "--run-dir", str(run), "--no-diagnostics"]) == 0
    return run, weights


def test_every_released_model_plans_every_query_and_is_scored(released):
    run, _ = released
    plans = [r.message for r in ChannelReader(run / "05_baselines.mcap").messages([channels.PLAN.topic])]
    by_method = {}
    for plan in plans:
        by_method.setdefault(plan.method, []).append(plan)
    assert set(by_method) == {"mean_path", *RELEASED_ROWS}
    assert len(by_method["gnm_released"]) == len(by_method["vint_released"]) == 3  # deterministic: one run
    assert len(by_method["nomad_released"]) == 3 * 2  # one per query and sampling seed
    for plan in plans:
        waypoints = np.array([[p.x, p.y] for p in plan.waypoints_units])
        assert waypoints.shape == (8, 2) and np.isfinite(waypoints).all()
    scores = json.loads((run / "scores.json").read_text())["methods"]
    assert RELEASED_ROWS <= set(scores)
    assert scores["nomad_released"]["seeds"] == [0, 1]
    report = (run / "report.md").read_text()
    for row in RELEASED_ROWS:
        assert f"| {row} |" in report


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
