"""The study's budget rule: a cap of examples seen, val checks every so many examples, patience, the best check's
weights kept, and every learned method's FLOPs, on micro runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from conftest import ROOT, micro_mix_run
from stages.cli import main
from swam_pipeline.budget import StopRule, ValCurve, step_flops
from swam_pipeline.errors import InputError

RULE = ["--max-examples", "800", "--check-every", "160", "--patience", "2", "--threads", "1"]
RULED_BASELINES = "mean_path,gnm,nomad,condition_encoder_only"


def ruled_baselines(run) -> list[str]:
    """The ruled run's baselines command."""
    return [*f"baselines --run-dir {run} --preset micro --methods {RULED_BASELINES} --seeds 1".split(), *RULE]


def test_rule_counts_steps_and_checks_in_examples():
    rule = StopRule(max_examples=1000, check_every=250, patience=2)
    assert rule.steps(80) == 13 and rule.steps(64) == 16
    due = [done for done in range(1, rule.steps(80) + 1) if rule.check_due(done, 80, rule.steps(80))]
    assert due == [4, 7, 10, 13]  # 320, 560, 800 examples passed multiples of 250; the last step
    assert not StopRule().active


def test_curve_keeps_the_best_and_runs_out_of_patience():
    curve = ValCurve(patience=2, examples_per_step=10)
    assert curve.add(5, 1.0) and not curve.add(10, 1.2) and not curve.exhausted()
    assert not curve.add(15, 1.1) and curve.exhausted()
    summary = curve.summary("val ATE")
    assert (summary["kept_step"], summary["kept_examples"], summary["best_val"]) == (5, 50, 1.0)
    assert summary["stopped_by"] == "patience"
    improving = ValCurve(patience=2, examples_per_step=10, checks=[(5, 50, 1.0), (10, 100, 0.9)])
    assert improving.summary("val ATE")["stopped_by"] == "cap, improving"


def test_step_flops_counts_forward_and_backward():
    layer = torch.nn.Linear(16, 8, bias=False)
    inputs = torch.randn(4, 16)
    flops = step_flops(lambda: layer(inputs).sum().backward())
    assert flops == 2 * (2 * 4 * 16 * 8)  # the forward product and the weight's gradient (the input needs none)


@pytest.fixture(scope="module")
def ruled_run(tmp_path_factory):
    run = micro_mix_run(tmp_path_factory.mktemp("rule"), "latents")
    assert main(["train", "--run-dir", str(run), "--preset", "micro", *RULE]) == 0
    assert main(["train", "--run-dir", str(run), "--preset", "micro", "--world-model", *RULE]) == 0
    assert main(ruled_baselines(run)) == 0
    assert main(["denoise", "--run-dir", str(run), "--steps", "4", "--seeds", "1"]) == 0
    assert main(["refine", "--run-dir", str(run), "--no-frames"]) == 0
    assert main(["score", "--run-dir", str(run), "--no-frames", "--no-diagnostics"]) == 0
    return run


def _report(folder):
    return json.loads((folder / "train_report.json").read_text())


def test_swam_ends_on_its_best_val_check(ruled_run):
    from swam_pipeline.evaluation.cached import val_ate_check
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.planner import Planner

    report = _report(ruled_run / "ckpt")
    assert report["val_metric"] == "val ATE" and report["examples_seen"] == report["steps"] * 12
    assert report["steps"] <= report["planned_steps"] == 67  # 800 examples of 4 clips and 8 condition pairs a step
    assert [check[1] for check in report["val_curve"]] == [check[0] * 12 for check in report["val_curve"]]
    assert report["flops_per_step"] > 0 and report["train_flops"] == report["flops_per_step"] * report["steps"]
    assert report["stopped_by"] in ("patience", "cap, improving")
    assert not (ruled_run / "ckpt" / "best_weights.safetensors").exists()
    planner = Planner.from_pretrained(ruled_run / "ckpt")
    val = load_segments(ChannelReader(ruled_run / "03_latents.mcap"), "val")
    score = val_ate_check(val, planner.vae, planner.training_scheduler, 100)
    assert report["kept_step"] < report["steps"]  # so the weights kept are not the last ones
    assert score(planner.model) == pytest.approx(report["best_val"], abs=1e-6)
    assert min(abs(score(planner.model) - check[2]) for check in report["val_curve"][1:]) > 1e-5
    assert main(["train", "--run-dir", str(ruled_run), "--preset", "micro", *RULE]) == 0  # up to date: not retrained
    assert _report(ruled_run / "ckpt") == report


def test_world_model_checks_its_val_loss(ruled_run):
    report = _report(ruled_run / "world_model")
    assert report["val_metric"] == "val loss" and report["planned_steps"] == 200  # 800 examples of 4 clips
    assert len(report["val_curve"]) >= 2 and report["best_val"] == min(c[2] for c in report["val_curve"])


@pytest.mark.parametrize("method,per_step", [("gnm", 8), ("nomad", 8), ("condition_encoder_only", 12)])
def test_baselines_check_their_val_ate(ruled_run, method, per_step):
    report = _report(ruled_run / "baselines" / method)
    assert report["val_metric"] == "val ATE" and report["flops_per_step"] > 0
    assert report["steps"] <= -(-800 // per_step) and report["kept_examples"] == report["kept_step"] * per_step
    assert np.isfinite(report["best_val"]) and report["best_val"] == min(c[2] for c in report["val_curve"])


def test_gnm_kept_the_weights_of_its_best_check(ruled_run):
    from swam_pipeline.baselines import load_planning_set
    from swam_pipeline.baselines.pretrained import load_baseline
    from swam_pipeline.datasets.splits import spread
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.metrics import mean_ate

    gnm = load_baseline("gnm", ruled_run / "baselines" / "gnm")
    val = load_planning_set(ChannelReader(ruled_run / "01_decoded.mcap"), "val", gnm.config.image_size)
    val = val.subset(spread(list(range(len(val))), 100))
    planned = gnm.plan(val.frames[val.start_rows], val.frames[val.goal_rows])
    assert mean_ate(planned, val.waypoints) == pytest.approx(
        _report(ruled_run / "baselines" / "gnm")["best_val"], abs=1e-6
    )


def test_rule_refuses_a_step_count_beside_it(ruled_run, capsys):
    assert main(["train", "--run-dir", str(ruled_run), "--preset", "micro", "--steps", "5", *RULE]) != 0
    assert "--max-examples" in capsys.readouterr().err


def test_study_rows_score_the_runs_again(ruled_run, tmp_path, monkeypatch):
    """A run's committed rows give its scores back, and two runs' rows pair into the study's table."""
    import sys

    sys.path.insert(0, str(ROOT / "scripts"))
    import study_rows

    saved = json.loads(study_rows.save_training(ruled_run, 0, tmp_path / "training").read_text())
    assert {"swam", "world_model", "gnm", "nomad", "condition_encoder_only"} <= set(saved["training"])
    path = study_rows.export(ruled_run, 0, tmp_path)
    rows = json.loads(path.read_text())
    assert rows["training"]["swam"]["val_metric"] == "val ATE"
    again = study_rows.scored([rows], "test")
    recorded = json.loads((ruled_run / "scores.json").read_text())["methods"]
    for method in ("swam", "gnm", "nomad", "mean_path", "condition_encoder_only"):
        assert again[method]["ate"] == pytest.approx(recorded[method]["ate"], abs=1e-3)
    second = json.loads(path.read_text()) | {"training_run": 1}
    second["training"]["gnm"]["seconds"] *= 2  # trained alone on more threads: the table's minutes stay run 0's
    for plan in second["test"]["plans"]:
        if plan["method"] == "gnm":
            plan["xy"] = [[x + 0.5, y] for x, y in plan["xy"]]
    (tmp_path / "run1.json").write_text(json.dumps(second))
    methods = study_rows.scored(study_rows.load_runs(tmp_path), "test")
    assert methods["gnm"]["training_runs"] == ["0", "1"] and methods["mean_path"]["training_runs"] == ["0"]
    assert methods["gnm"]["ate_std"] > 0 and methods["swam"]["ate_std"] == pytest.approx(0, abs=1e-12)
    text = study_rows.report(tmp_path)
    assert "| gnm |" in text and (tmp_path / "README.md").read_text() == text
    curve = rows["training"]["gnm"]["val_curve"]
    kept = rows["training"]["gnm"]["kept_examples"]
    assert "| gnm | 0 | val ATE | " in text and f"{kept / 1000:,.0f}: " in text and "*" in text
    assert len(curve) >= 2
    assert rows["stages"]["baselines"]["peak_rss_mb"] > 0 and "| baselines | 0 / 1 | " in text
    episodes = [f"outdoor-test-b8-{k:03d}" for k in range(40)]
    driven = [
        {
            "training_run": run,
            "navigate_episodes": {
                "swam": {e: [int(k % 4 != 0), 0.5] for k, e in enumerate(episodes)},  # 0.75
                "gnm": {e: [int(k % 2 == run), 0.5] for k, e in enumerate(episodes)},  # 0.50
                "mean_path": {e: [int(k % 5 == 0), 0.5] for k, e in enumerate(episodes)},  # 0.20
                "oracle": {e: [1, 1.0] for e in episodes},
            },
        }
        for run in (0, 1)
    ]
    loop = study_rows.closed_loop(driven)
    assert loop["swam"]["success"] == 0.75 and loop["gnm"]["success_runs"] == [0.5, 0.5]
    assert (
        loop["mean_path"]["interval"]["difference"] == pytest.approx(0.55) and loop["mean_path"]["vs_swam"] == "better"
    )
    assert loop["gnm"]["interval"]["interval"][0] < 0.25 < loop["gnm"]["interval"]["interval"][1]
    assert "vs_swam" not in loop["oracle"] and "vs_swam" not in loop["swam"]
    entry = lambda stage, seconds, rank=0: json.dumps(  # noqa: E731
        {"stage": stage, "seconds": seconds, "peak_rss_mb": seconds * 10, "rank": rank}
    )
    study = tmp_path / "study"
    (study / "seeds" / "0" / "world_model").mkdir(parents=True)
    (study / "seeds" / "1").mkdir()
    (study / "seeds" / "0" / "stage_log.jsonl").write_text(entry("train", 5) + "\n" + entry("denoise", 2) + "\n")
    (study / "seeds" / "0" / "world_model" / "train_progress.json").write_text(
        json.dumps({"planned_steps": 16000, "val_curve": [[800, 12800, 0.5], [1600, 25600, 0.6]]})
    )
    assert study_rows.status(study, tmp_path) == [
        "training run 0: SWAM, denoise done; next: refine; rows written (" + str(tmp_path / "run0.json") + ")",
        "training run 1: nothing done; next: SWAM; rows written (" + str(tmp_path / "run1.json") + ")",
    ]
    (study / "seeds" / "0" / "stage_log.jsonl").write_text(
        "\n".join(entry(stage, 1) for stage in ("train", "denoise", "refine"))
    )
    assert (
        "refine done; next: world model (checked at step 1,600 of 16,000: 0.600 (best 0.500 at 800)); rows not "
        in (study_rows.status(study, tmp_path / "nowhere")[0])
    )
    (study / "seeds" / "1" / "stage_log.jsonl").write_text(
        "\n".join(entry(stage, 1) for stage in ("train", "denoise", "refine", "train --world-model"))
    )
    (study / "seeds" / "1" / "baselines" / "gnm").mkdir(parents=True)
    (study / "seeds" / "1" / "baselines" / "gnm" / ".swam_output").write_text("{}")
    (study / "seeds" / "1" / "baselines" / ".nomad.progress.pt").write_bytes(b"")
    assert "next: baselines (models finished: gnm; under way: nomad)" in study_rows.status(study, tmp_path)[1]
    log = tmp_path / "data" / "stage_log.jsonl"
    log.parent.mkdir()
    log.write_text(
        "\n".join([entry("latents", 2400), entry("latents", 3), entry("depth", 9, 1), "{cut", entry("train", 1)])
    )
    assert study_rows.stage_costs(log.parent, leave_out={"train"}) == {
        "latents": {"seconds": 2400, "peak_rss_mb": 24000}
    }
    assert study_rows._training_of([second, rows], "gnm")["minutes"] == rows["training"]["gnm"]["seconds"] / 60
    both = study_rows._training_of([rows], "nwm_nomad_x16")  # the world model's cost and nomad's, together
    world, nomad = rows["training"]["world_model"], rows["training"]["nomad"]
    assert both["flops"] == pytest.approx(world["train_flops"] + nomad["train_flops"])
    assert study_rows._training_of([rows], "nwm_cem")["flops"] == pytest.approx(world["train_flops"])
    assert study_rows._training_of([rows], "nwm_nomad_x16_released") is None  # not trained here
    readme = tmp_path / "page.md"
    readme.write_text(f"# a page\n{study_rows.STUDY_BEGIN}\nstale\n{study_rows.STUDY_END}\nafter\n")
    study_rows.write_headline(readme, study_rows.load_runs(tmp_path))
    page = readme.read_text()
    assert "stale" not in page and page.startswith("# a page\n") and page.endswith(f"{study_rows.STUDY_END}\nafter\n")
    swam_line = next(line for line in page.splitlines() if line.startswith("| **SWAM** |"))
    assert f"**{again['swam']['ate']:.2f} ± 0.00**" in swam_line
    gnm_line = next(line for line in page.splitlines() if line.startswith("| GNM |"))
    gnm = methods["gnm"]
    assert f"| {gnm['ate']:.2f} ± {gnm['ate_std']:.2f} |" in gnm_line and f"{gnm['vs_swam']} [" in gnm_line
    import docs_check

    monkeypatch.setattr(docs_check, "RESULTS", tmp_path / "results")
    (tmp_path / "results" / "study").mkdir(parents=True)
    for run in tmp_path.glob("run*.json"):
        (tmp_path / "results" / "study" / run.name).write_bytes(run.read_bytes())
    assert docs_check.check_study_headline(page) == []
    assert docs_check.check_study_headline(page.replace(swam_line, swam_line.replace("SWAM", "SWAM?"))) != []
    with pytest.raises(InputError, match="no .* lines to write"):
        study_rows.write_headline(tmp_path / "README.md", study_rows.load_runs(tmp_path))


def test_baselines_run_again_reuse_the_models_they_finished(ruled_run, capsys):
    """A baselines stage cut short after training (its output never written, as on a lost machine) reuses, when run
    again with the same settings, every model it had trained, and their choices on val; --force trains again.
    (Last in this file: it rewrites the run's baselines.)"""
    models = ruled_run / "baselines"
    weights = {p: p.read_bytes() for p in models.rglob("*.safetensors")}
    (ruled_run / "05_baselines.mcap").unlink()
    capsys.readouterr()
    assert main(ruled_baselines(ruled_run)) == 0
    output = capsys.readouterr()
    for method in ("gnm", "nomad", "condition_encoder_only"):
        assert f"{method}: trained earlier with these inputs and settings: {models / method} reused" in output.err
    assert "nomad: temperature" not in output.err  # the one chosen with it is kept
    assert {p: p.read_bytes() for p in models.rglob("*.safetensors")} == weights
    assert (ruled_run / "05_baselines.mcap").is_file()
    assert main([*ruled_baselines(ruled_run), "--force"]) == 0
    assert "reused" not in capsys.readouterr().err


def test_a_baseline_cut_short_goes_on_from_its_last_check(ruled_run, tmp_path):
    """A training stopped after a check (the machine lost) and run again with its progress file ends with the weights
    and the val curve of one that was never stopped."""
    import dataclasses

    from swam_pipeline.baselines import GNM_PRESETS, load_planning_set
    from swam_pipeline.baselines.pretrained import train_baseline
    from swam_pipeline.baselines.training import FitProgress
    from swam_pipeline.mcap_io import ChannelReader

    kwargs, preset = GNM_PRESETS["micro"]
    rule = StopRule(max_examples=800, check_every=160, patience=0)
    config = dataclasses.replace(preset, stop_rule=rule)
    decoded = ChannelReader(ruled_run / "01_decoded.mcap")
    size = tuple(kwargs.get("image_size", (64, 64)))
    training, val = load_planning_set(decoded, "train", size), load_planning_set(decoded, "val", size)
    whole, whole_report = train_baseline("gnm", "micro", training, val, config)

    class Lost(Exception):
        pass

    first_check = -(-rule.check_every // config.batch_size)

    def lost_after_the_first_check(step, loss):
        if step == first_check + 1:
            raise Lost

    progress = FitProgress(tmp_path / "gnm.progress.pt", "settings")
    with pytest.raises(Lost):
        train_baseline("gnm", "micro", training, val, config, on_step=lost_after_the_first_check, progress=progress)
    assert progress.path.is_file()
    ran = []
    resumed, report = train_baseline(
        "gnm", "micro", training, val, config, on_step=lambda step, loss: ran.append(step), progress=progress
    )
    assert ran[0] == first_check and len(ran) == whole_report["steps"] - first_check  # from the check, not from 0
    assert report["val_curve"] == whole_report["val_curve"] and report["steps"] == whole_report["steps"]
    assert report["resumed_from_step"] == first_check and "resumed_from_step" not in whole_report
    for key, tensor in whole.state_dict().items():
        assert torch.equal(resumed.state_dict()[key], tensor), key
    other = FitProgress(progress.path, "other settings")
    assert other.load() is None  # another training's state is not read


def test_the_condition_regressor_cut_short_goes_on_from_its_last_check(ruled_run, tmp_path):
    """The condition encoder alone, under the rule, stopped after its first check and run again with its progress
    file: the same weights and val curve as an uncut training, the steps after the check alone run again."""
    import dataclasses

    from swam_pipeline.baselines.condition_regressor import train_condition_regressor
    from swam_pipeline.baselines.training import FitProgress
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import TRAIN_PRESETS

    rule = StopRule(max_examples=800, check_every=160, patience=0)
    config = dataclasses.replace(TRAIN_PRESETS["micro"], stop_rule=rule)
    reader = ChannelReader(ruled_run / "03_latents.mcap")
    training, val = load_segments(reader), load_segments(reader, "val")
    whole, whole_report = train_condition_regressor(training, val, "micro", config)
    per_step = config.batch_size + config.condition_batch_size
    first_check = -(-rule.check_every // per_step)

    class Lost(Exception):
        pass

    def lost(step, loss):
        if step == first_check + 1:
            raise Lost

    progress = FitProgress(tmp_path / "regressor.progress.pt", "settings")
    with pytest.raises(Lost):
        train_condition_regressor(training, val, "micro", config, on_step=lost, progress=progress)
    ran = []
    resumed, report = train_condition_regressor(
        training, val, "micro", config, on_step=lambda step, loss: ran.append(step), progress=progress
    )
    assert ran[0] == first_check and report["val_curve"] == whole_report["val_curve"]
    for key, tensor in whole.state_dict().items():
        assert torch.equal(resumed.state_dict()[key], tensor), key
