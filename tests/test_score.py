"""Baselines and scoring on a micro run: 05_baselines.mcap, 06_scores.mcap, scores.json and report.md."""

import swam_pipeline  # noqa: F401

import json

import numpy as np
import pytest
import torch

from conftest import micro_run, small_world
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.baselines import GNMPolicy, NoMaDPolicy, load_planning_set
from swam_pipeline.baselines.oracle import ORACLES, path_length
from swam_pipeline.comparison import ate_table, compact_per_query, expand_per_query, paired_interval
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.metrics import ate, rpe
from swam_pipeline.sampling import query_seed

SMALL = small_world(test_trajectories=2, queries=3)
NWM_METHODS = {"nwm_nomad_x2", "nwm_nomad_x4", "nwm_nomad_x8", "nwm_nomad_x16", "nwm_cem"}


def nwm_rows(run) -> set[str]:
    """The world-model planners' rows of a run, with the previous rule's beside them where its candidate temperature
    (chosen on val) is not the previous rule's."""
    from swam_pipeline.baselines.nwm import PREVIOUS_CANDIDATE_TEMPERATURE, PREVIOUS_RULE_METHOD

    report = json.loads((run / "baselines" / "nomad" / "train_report.json").read_text())
    changed = report["candidate_temperature"] != PREVIOUS_CANDIDATE_TEMPERATURE
    return NWM_METHODS | ({PREVIOUS_RULE_METHOD} if changed else set())


def plans_of(run) -> int:
    """PLANS, and the previous rule's row of one sampling seed on 3 queries where the run has it."""
    return PLANS + 3 * len(nwm_rows(run) - NWM_METHODS)


METHOD_KEYS = {
    "ate",
    "rpe",
    "success@1.0",
    "success@0.5",
    "success@0.25",
    "psnr",
    "ssim",
    "lpips",
    "goal_psnr",
    "time_s",
    "time_breakdown",
    "queries",
    "seeds",
    "training_runs",
    "ate_runs",
    "ate_std",
    "spread",
    "vs_swam",
    "vs_swam_interval",
    "headroom_share",
}
# Plans of one micro run: swam x 2 sampling seeds, mean_path, gnm, nomad x 3, nwm_nomad_x2..x16 x 3, nwm_cem x 1, on 3
# queries.
PLANS = 3 * 2 + 3 + 3 + 3 * 3 + 4 * 3 * 3 + 3


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    run = micro_run(tmp_path_factory.mktemp("score"), SMALL, "refine", {"denoise": ["--seeds", "2"]})
    assert main(["train", "--run-dir", str(run), "--preset", "micro", "--world-model", "--threads", "1"]) == 0
    assert (
        main(["baselines", "--run-dir", str(run), "--preset", "micro", "--threads", "1", "--goal-steps", "6,10"]) == 0
    )
    assert main(["score", "--run-dir", str(run)]) == 0
    return run


def test_scores_json_keeps_its_contract(scored):
    document = json.loads((scored / "scores.json").read_text())
    assert set(document["methods"]) == {"swam", "mean_path", "gnm", "nomad", *nwm_rows(scored), *ORACLES}
    for name, method in document["methods"].items():
        assert METHOD_KEYS <= set(method), name
        assert method["queries"] == 3 and method["lpips"] is None  # no AlexNet weights here: null, never 0
        assert method["training_runs"] == ["0"]
    methods = document["methods"]
    assert (
        methods["swam"]["seeds"] == [0, 1]
        and methods["gnm"]["seeds"] == [0]
        and methods["nomad"]["seeds"] == [0, 1, 2]
    )
    assert methods["swam"]["psnr"] > 0 and methods["gnm"]["psnr"] is None
    # One training run: no spread over training runs, so nothing is ranked against SWAM.
    assert (
        methods["swam"]["spread"] == "sampling seeds" and methods["gnm"]["vs_swam"] == "not ranked (one training run)"
    )
    # ... but the paired interval over the queries is there, and it is the one the per-query rows give
    interval = methods["gnm"]["vs_swam_interval"]
    rows = document["per_query"]
    again = paired_interval(ate_table(rows, "swam"), ate_table(rows, "gnm"))
    assert interval == again and interval["queries"] == 3 and interval["training_runs"] == [1, 1]
    compact = compact_per_query(rows)
    assert len(expand_per_query(compact)) == len(rows)
    assert paired_interval(ate_table(expand_per_query(compact), "swam"), ate_table(expand_per_query(compact), "gnm"))[
        "difference"
    ] == pytest.approx(interval["difference"], abs=1e-3)
    assert len(rows) == plans_of(scored) + len(ORACLES) * 3
    for row in rows:
        assert {"id", "method", "run", "seed", "pred_xy", "gt_xy", "ate", "rpe", "final_distance", "time_s"} <= set(
            row
        )
        assert np.shape(row["pred_xy"]) == (8, 2) == np.shape(row["gt_xy"])
        assert row["ate"] == pytest.approx(ate(np.array(row["pred_xy"]), np.array(row["gt_xy"])), abs=1e-5)
        assert row["rpe"] == pytest.approx(rpe(np.array(row["pred_xy"]), np.array(row["gt_xy"])), abs=1e-5)
    swam = [r for r in rows if r["method"] == "swam"]
    for seed in (0, 1):  # per seed the mean over queries, then the mean over seeds
        assert len([r for r in swam if r["seed"] == seed]) == 3
    assert methods["swam"]["ate"] == pytest.approx(np.mean([r["ate"] for r in swam]))
    # Time per episode is what a robot pays, in parts: SWAM from the RGB images (depth estimation and encoding
    # included);
    # the world-model planners with their rollouts one after another (the paper's timing), measured on the first
    # queries. VGAR's actions also pay the forward pass for its tokens.
    chosen = json.loads((scored / "ckpt" / "planner.json").read_text())["sampling"]["action_source"]
    assert set(methods["swam"]["time_breakdown"]) == {"depth", "encode", "denoise", "vgar"} | (
        {"vgar_tokens"} if chosen == "vgar" else set()
    )
    assert methods["swam"]["time_s"] == pytest.approx(sum(methods["swam"]["time_breakdown"].values()), rel=1e-6)
    timing = ChannelReader(scored / "05_baselines.mcap").metadata("swam.nwm_nomad")
    per_rollout = float(timing["sequential_seconds_per_rollout"])
    assert per_rollout > 0 and timing["sequential_queries"] == "3"
    for n in (2, 4, 8, 16):
        breakdown = methods[f"nwm_nomad_x{n}"]["time_breakdown"]
        assert set(breakdown) == {"sample", "encode", "rollouts", "rank"} and breakdown["rollouts"] == pytest.approx(
            n * per_rollout
        )
    assert methods["nwm_cem"]["time_breakdown"]["rollouts"] == pytest.approx(32 * per_rollout)
    # beside the sequential time charged, each world-model planner's time with its rollouts batched
    batched = document["run"]["world_model_batched_seconds"]
    assert set(batched) == nwm_rows(scored)
    assert all(0 < seconds for seconds in batched.values())
    assert f"nwm_nomad_x16 {batched['nwm_nomad_x16']:.3f} s" in (scored / "report.md").read_text()
    # Frames 1-7 are scored; the goal slot apart. The world model's frames for the chosen path have their rows; the
    # trivial floors too.
    assert (
        methods["nwm_nomad_x16"]["psnr"] > 0
        and methods["nwm_cem"]["psnr"] > 0
        and methods["nwm_nomad_x8"]["psnr"] is None
    )
    assert methods["swam"]["goal_psnr"] > 0 and set(document["frame_floors"]) == {"copy_start", "start_goal_blend"}
    # What was run: the splits, each method's training cost, the depth the planner saw.
    run = document["run"]
    assert (
        run["splits"]["test"]["queries"] == 3
        and run["splits"]["val"]["trajectories"] == 1
        and run["splits"]["train"]["trajectories"] == 2
    )
    for method in ("swam", "world_model", "gnm", "nomad"):
        assert {"steps", "samples_seen", "seconds", "budget_s", "stopped_early"} <= set(run["training"][method]), (
            method
        )
    assert (
        run["depth"]["backend"] == "learned"
        and {"abs_rel", "delta1"} <= set(run["depth"]["test"])
        and run["depth"]["val"]["frames"] > 0
    )


def test_oracle_rows_plan_from_the_true_goal_pose_and_measure_the_headroom(scored):
    document = json.loads((scored / "scores.json").read_text())
    methods, rows = document["methods"], document["per_query"]
    mean_path = np.array(next(r["pred_xy"] for r in rows if r["method"] == "mean_path"))
    for row in (r for r in rows if r["method"] in ORACLES):
        truth = np.array(row["gt_xy"])
        if row["method"] == "oracle_distance":
            expected = mean_path * path_length(truth) / path_length(mean_path)
            np.testing.assert_allclose(row["pred_xy"], expected, atol=1e-5)
        else:  # the curve ends on the true goal; its heading there is the true one (checked in test_metrics)
            np.testing.assert_allclose(row["pred_xy"][-1], truth[-1], atol=1e-5)
        assert row["run"] == "0" and row["seed"] == 0
    for name in ORACLES:
        assert methods[name]["vs_swam"] is None and methods[name]["spread"] == "none (deterministic)"
    floor, oracle = methods["mean_path"]["ate"], methods["oracle_goal_pose"]["ate"]
    assert oracle < floor
    assert methods["mean_path"]["headroom_share"] == 0 and methods["oracle_goal_pose"]["headroom_share"] == 1
    for m in methods.values():
        assert m["headroom_share"] == pytest.approx((floor - m["ate"]) / (floor - oracle))
    report = (scored / "report.md").read_text()
    assert "| oracle_goal_pose (oracle) |" in report and "| oracle_distance (oracle) |" in report
    assert "share of the headroom" in report


def test_baselines_are_real_models_on_the_same_split(scored):
    decoded = ChannelReader(scored / "01_decoded.mcap")
    training = load_planning_set(decoded, "train", (32, 32))
    plans = {
        (r.message.method, r.message.id): r.message
        for r in ChannelReader(scored / "05_baselines.mcap").messages([channels.PLAN.topic])
    }
    mean = training.waypoints.mean(axis=0)  # the mean path of the segments' own goals, not of the extra ones
    for name in ("gnm", "nomad"):
        trained = json.loads((scored / "baselines" / name / "train_report.json").read_text())
        assert trained["goal_steps"] == [6, 10] and trained["segments"] > len(training)
    for (method, _), plan in plans.items():
        if method == "mean_path":
            np.testing.assert_allclose([[w.x, w.y] for w in plan.waypoints_units], mean, atol=1e-9)
    model = GNMPolicy.from_pretrained(scored / "baselines" / "gnm")
    queries = load_planning_set(decoded, "test", tuple(model.config.image_size))
    first = (queries.frames[queries.start_rows[:1]], queries.frames[queries.goal_rows[:1]])
    np.testing.assert_allclose(
        [[w.x, w.y] for w in plans[("gnm", queries.ids[0])].waypoints_units], model.plan(*first)[0], atol=1e-5
    )
    nomad = NoMaDPolicy.from_pretrained(scored / "baselines" / "nomad")
    seeded = {
        (r.message.id, r.message.seed): r.message
        for r in ChannelReader(scored / "05_baselines.mcap").messages([channels.PLAN.topic])
        if r.message.method == "nomad"
    }
    for seed in (0, 2):  # the stage's samples are the model's, seed for seed
        np.testing.assert_allclose(
            [[w.x, w.y] for w in seeded[(queries.ids[0], seed)].waypoints_units],
            nomad.plan(*first, seed=query_seed(seed, queries.ids[0]))[0],
            atol=1e-5,
        )
    assert not np.allclose(nomad.plan(*first, seed=0, temperature=1.0), nomad.plan(*first, seed=2, temperature=1.0))


def test_report_and_mcap_files(scored, mcapcheck):
    report = (scored / "report.md").read_text()
    assert (
        "Table 2 analogue" in report and "Table 1 analogue" in report and "| swam |" in report and "| gnm |" in report
    )
    assert (
        "SWAM against the best baseline" in report and "paper ATE" in report and "Time per episode, in parts" in report
    )
    assert "(trivial floor)" in report and "Depth the planner sees" in report
    for name in ("success_curves.png", "trajectories.png", "frames.png"):
        assert (scored / "report" / name).stat().st_size > 1000
        assert f"report/{name}" in report
    counts = ChannelReader(scored / "06_scores.mcap").topics()
    assert counts["/scores/query"] == plans_of(scored) + len(ORACLES) * 3
    assert "SWAM against the best baseline, oracle" not in report  # the oracles are no baselines
    for name in ("05_baselines.mcap", "06_scores.mcap"):
        mcapcheck(scored / name)
    assert "ranked by 1 - SSIM" in ChannelReader(scored / "05_baselines.mcap").metadata("swam.nwm_nomad")["planner"]
    assert (
        ChannelReader(scored / "05_baselines.mcap").topics()["/baselines/rollout"] == 3 * 3 + 3
    )  # nwm_nomad_x16 x 3 seeds, nwm_cem
    assert main(["score", "--run-dir", str(scored)]) == 0  # up to date: nothing redone


def test_lpips_with_local_weights(scored, tmp_path, capsys):
    import shutil

    from test_lpips import write_weights

    run = tmp_path / "run"
    shutil.copytree(scored, run)
    write_weights(tmp_path / "lpips")
    assert main(["score", "--run-dir", str(run), "--lpips-weights", str(tmp_path / "lpips")]) == 0
    document = json.loads((run / "scores.json").read_text())
    swam = document["methods"]["swam"]
    assert swam["lpips"] > 0 and swam["depth_lpips"] > 0 and document["methods"]["gnm"]["lpips"] is None
    assert str(tmp_path / "lpips") in document["run"]["lpips_note"]
    metrics = [
        r.message
        for r in ChannelReader(run / "06_scores.mcap").messages([channels.QUERY_METRICS.topic])
        if r.message.method == "swam"
    ]
    assert all(m.available and m.value > 0 for q in metrics for m in q.metrics if m.name == "lpips")
    assert main(["score", "--run-dir", str(run), "--force", "--lpips-weights", str(tmp_path / "absent")]) != 0
    assert "alexnet-owt-7be5be79.pth" in capsys.readouterr().err


def test_ablation_variants_are_scored_with_their_frames(scored, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(scored, run)
    variant = run / "ablation" / "cogvideox_joint"  # as `make ablation` lays it out
    variant.mkdir(parents=True)
    for shared in ("01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "vae"):
        (variant / shared).symlink_to(f"../../{shared}")
    assert (
        main(
            [
                "train",
                "--run-dir",
                str(variant),
                "--preset",
                "micro",
                "--threads",
                "1",
                "--no-depth",
                "--no-tsr",
                "--no-vgar",
            ]
        )
        == 0
    )
    assert main(["denoise", "--run-dir", str(variant), "--steps", "4", "--seeds", "2"]) == 0
    assert main(["refine", "--run-dir", str(variant), "--method", "cogvideox_joint", "--no-frames"]) == 0
    assert main(["score", "--run-dir", str(run)]) == 0
    document = json.loads((run / "scores.json").read_text())
    joint, swam = document["methods"]["cogvideox_joint"], document["methods"]["swam"]
    assert joint["seeds"] == [0, 1] and joint["queries"] == 3 and joint["psnr"] > 0 and joint["depth_psnr"] is None
    assert swam["depth_psnr"] > 0
    from swam_pipeline.mcap_io import ChannelReader

    planned = {
        (r.message.id, r.message.seed): [[w.x, w.y] for w in r.message.waypoints_units]
        for r in ChannelReader(variant / "05_plan.mcap").messages([channels.PLAN.topic])
    }
    scored_plans = {
        (q["id"], q["seed"]): q["pred_xy"] for q in document["per_query"] if q["method"] == "cogvideox_joint"
    }
    assert scored_plans.keys() == planned.keys() and all(
        np.allclose(scored_plans[k], planned[k]) for k in planned
    )  # the variant's own plans
    report = (run / "report.md").read_text()
    assert "Table 5 analogue" in report and "| cogvideox_joint |" in report.split("Table 5 analogue")[1]

    # Scoring again (here: the run's scores gone) takes the variant's frame metrics from its memo.
    memo = variant / "06_score_memo.json"
    assert set(json.loads(memo.read_text())) == {"frames", "diagnostics"}
    (run / "06_scores.mcap").unlink()
    capsys.readouterr()
    assert main(["score", "--run-dir", str(run)]) == 0
    out = capsys.readouterr().err
    assert f"frames of {variant} from 06_score_memo.json" in out and f"diagnostics of {variant} from" in out
    again = json.loads((run / "scores.json").read_text())
    assert again["methods"]["cogvideox_joint"] == joint and again["frame_floors"] == document["frame_floors"]
    assert again["diagnostics"] == document["diagnostics"]
    # A memo cut short is not read as whole: the frames are scored again, to the same figures.
    memo.write_text(memo.read_text()[:40])
    (run / "06_scores.mcap").unlink()
    assert main(["score", "--run-dir", str(run)]) == 0
    assert f"of {variant} from" not in capsys.readouterr().err
    assert json.loads((run / "scores.json").read_text())["methods"]["cogvideox_joint"] == joint
    assert json.loads(memo.read_text())["frames"]["fingerprint"]
    # An edited value (its fingerprint kept), or one of the wrong type, is not trusted either: computed again.
    for edit in (lambda value: {**value, "floors": {"copy_start": 999}}, lambda value: "garbage"):
        kept = json.loads(memo.read_text())
        kept["diagnostics"]["value"] = edit(kept["diagnostics"]["value"])
        kept["frames"]["value"] = edit(kept["frames"]["value"])
        memo.write_text(json.dumps(kept))
        (run / "06_scores.mcap").unlink()
        assert main(["score", "--run-dir", str(run)]) == 0
        assert "does not match its checksum (edited or damaged): computed again" in capsys.readouterr().err
        rescored = json.loads((run / "scores.json").read_text())
        assert rescored["methods"]["cogvideox_joint"] == joint and rescored["diagnostics"] == document["diagnostics"]


def test_zero_shot_row_scores_the_trained_models_on_an_unseen_style(scored, tmp_path, capsys):
    import dataclasses
    import shutil

    from swam_pipeline.world.layout import write_world

    run = tmp_path / "run"
    shutil.copytree(scored, run)
    indoor = dataclasses.replace(SMALL, world=dataclasses.replace(SMALL.world, style="indoor"), train_trajectories=1)
    root = write_world(tmp_path / "indoor", indoor, workers=1)
    unseen = run / "zero_shot"
    ckpt = ["--ckpt", str(run / "ckpt")]
    depth = ["--backend", "learned", "--weights", str(run / "depth_model")]
    for command in (
        ["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(unseen)],
        ["depth", "--run-dir", str(unseen), *depth],
        ["latents", "--run-dir", str(unseen), "--vae", str(run / "vae")],
        ["denoise", "--run-dir", str(unseen), "--steps", "4", *ckpt],
        ["refine", "--run-dir", str(unseen), "--no-frames", *ckpt],
        ["baselines", "--run-dir", str(unseen), "--preset", "micro", "--models-from", str(run)],
        ["score", "--run-dir", str(unseen), *ckpt],
        ["score", "--run-dir", str(run)],
    ):
        assert main(command) == 0, command
    assert not (unseen / "baselines").exists()  # nothing was trained on the unseen style
    zero_shot = json.loads((run / "scores.json").read_text())["zero_shot"]
    assert (
        set(zero_shot["methods"]) == {"swam", "mean_path", "gnm", "nomad", *nwm_rows(run), *ORACLES}
        and zero_shot["queries"] == 3
    )
    assert zero_shot["methods"]["oracle_goal_pose"]["headroom_share"] == 1
    unseen_scores = json.loads((unseen / "scores.json").read_text())["methods"]
    assert zero_shot["methods"]["gnm"]["ate"] == unseen_scores["gnm"]["ate"]
    plans = {
        r.message.method: r.message
        for r in ChannelReader(unseen / "05_baselines.mcap").messages([channels.PLAN.topic])
    }
    np.testing.assert_allclose(
        [[w.x, w.y] for w in plans["mean_path"].waypoints_units],
        json.loads((run / "baselines" / "mean_path" / "mean_path.json").read_text())["waypoints_units"],
        atol=1e-9,
    )
    table4 = (run / "report.md").read_text().split("Table 4 analogue")[1]
    assert "| method | ATE in distribution (these models) | ATE zero-shot |" in table4
    in_distribution = json.loads((run / "scores.json").read_text())["methods"]["gnm"]["ate"]
    gnm_row = next(line for line in table4.splitlines() if line.startswith("| gnm |"))
    assert gnm_row.split(" | ")[1] == f"{in_distribution:.2f}"
    # Another training run's models scored on the unseen style (make seeds): the row is their mean, with the spread.
    other = json.loads((unseen / "scores.json").read_text())
    other["methods"]["gnm"]["ate"] += 0.2
    (run / "seeds" / "1" / "zero_shot").mkdir(parents=True)
    (run / "seeds" / "1" / "zero_shot" / "scores.json").write_text(json.dumps(other))
    assert main(["score", "--run-dir", str(run), "--no-frames"]) == 0
    gnm = json.loads((run / "scores.json").read_text())["zero_shot"]["methods"]["gnm"]
    assert gnm["training_runs"] == ["0", "1"] and gnm["ate"] == pytest.approx(unseen_scores["gnm"]["ate"] + 0.1)
    assert gnm["ate_std"] == pytest.approx(0.2 / 2**0.5)
    table4 = (run / "report.md").read_text().split("Table 4 analogue")[1]
    assert f"| {gnm['ate']:.2f} ± {gnm['ate_std']:.2f} |" in table4 and "std over 2 training runs" in table4
    # An ablation variant scored on the unseen style too (make ablation): its own row, beside its ATE in distribution.
    variant = run / "ablation" / "swam_vgar"
    (variant / "zero_shot").mkdir(parents=True)
    for name in ("01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "vae", "04_denoised.mcap", "ckpt"):
        (variant / name).symlink_to(run / name)
        if name.endswith(".mcap"):
            (variant / "zero_shot" / name).symlink_to(unseen / name)
    for folder in (variant, variant / "zero_shot"):
        refine = ["refine", "--run-dir", str(folder), "--method", "swam_vgar", "--actions", "vgar", "--no-frames"]
        assert main([*refine, *ckpt]) == 0
    assert main(["score", "--run-dir", str(variant / "zero_shot"), *ckpt, "--no-frames", "--no-diagnostics"]) == 0
    assert main(["score", "--run-dir", str(run), "--no-frames"]) == 0
    document = json.loads((run / "scores.json").read_text())
    unseen_vgar = json.loads((variant / "zero_shot" / "scores.json").read_text())["methods"]["swam_vgar"]
    assert document["zero_shot"]["methods"]["swam_vgar"]["ate"] == unseen_vgar["ate"]
    assert document["zero_shot"]["methods"]["gnm"]["training_runs"] == ["0", "1"]  # the run's rows are kept
    table4 = (run / "report.md").read_text().split("Table 4 analogue")[1]
    vgar_row = next(line for line in table4.splitlines() if line.startswith("| swam_vgar |"))
    assert f"| {document['methods']['swam_vgar']['ate']:.2f} | {unseen_vgar['ate']:.2f} |" in vgar_row
    assert (
        main(
            [
                "baselines",
                "--run-dir",
                str(unseen),
                "--preset",
                "micro",
                "--models-from",
                str(tmp_path),
                "--force",
                "--methods",
                "mean_path,gnm",
            ]
        )
        != 0
    )
    assert "run `swam baselines` on that run first" in capsys.readouterr().err


def test_val_scores_every_method_on_the_val_queries_without_reading_test(scored, tmp_path, monkeypatch):
    import shutil

    from swam_pipeline.datasets.splits import selects

    run = tmp_path / "run"
    shutil.copytree(scored, run)
    val = run / "val"
    val.mkdir()
    for name in ("01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "vae"):
        (val / name).symlink_to(run / name)
    ckpt = ["--ckpt", str(run / "ckpt")]
    monkeypatch.setenv("SWAM_HELD_OUT", "test")  # what make val runs under: reading a test query fails
    for command in (
        ["denoise", "--run-dir", str(val), "--steps", "4", "--split", "val", *ckpt],
        ["refine", "--run-dir", str(val), "--no-frames", "--split", "val", *ckpt],
        ["baselines", "--run-dir", str(val), "--preset", "micro", "--models-from", str(run), "--split", "val"],
        ["score", "--run-dir", str(val), "--no-frames", "--no-diagnostics", "--split", "val", *ckpt],
    ):
        assert main(command) == 0, command
    monkeypatch.delenv("SWAM_HELD_OUT")
    val_queries = {
        r.message.id
        for r in ChannelReader(run / "01_decoded.mcap").messages([channels.SEGMENT.topic])
        if selects(r.message, "val")
    }
    planned = {r.message.id for r in ChannelReader(val / "05_baselines.mcap").messages([channels.PLAN.topic])}
    assert val_queries and planned == val_queries
    val_scores = json.loads((val / "scores.json").read_text())
    assert val_scores["run"]["query_split"] == "val" and val_scores["run"]["queries"] == len(val_queries)
    assert main(["score", "--run-dir", str(run), "--no-frames"]) == 0
    document = json.loads((run / "scores.json").read_text())
    assert set(document["val"]["methods"]) == {"swam", "mean_path", "gnm", "nomad", *nwm_rows(run), *ORACLES}
    assert document["val"]["methods"]["gnm"]["ate"] == val_scores["methods"]["gnm"]["ate"]
    section = (run / "report.md").read_text().split("## Val: in distribution, where choices are made")[1]
    gnm_row = next(line for line in section.splitlines() if line.startswith("| gnm |"))
    assert gnm_row.split(" | ")[1:3] == [
        f"{document['methods']['gnm']['ate']:.2f}",
        f"{val_scores['methods']['gnm']['ate']:.2f}",
    ]


def test_nwm_nomad_ranks_nested_candidates_rolled_out_by_the_world_model(scored, capsys):
    from swam_pipeline.baselines.nwm import NWMPlanner, WorldModelRollouts
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.planner import Planner
    from swam_pipeline.sampling import denoise, make_sampler

    world = Planner.from_pretrained(scored / "world_model", world_model=True)
    assert (
        world.model.condition_encoder is None and not world.model.config.use_vgar and not world.model.config.use_depth
    )
    assert json.loads((scored / "world_model" / "train_config.json").read_text())["world_model"] is True
    nomad = NoMaDPolicy.from_pretrained(scored / "baselines" / "nomad")
    queries = load_planning_set(ChannelReader(scored / "01_decoded.mcap"), "test", tuple(nomad.config.image_size))
    latents = load_segments(ChannelReader(scored / "03_latents.mcap"), "test")
    row = latents.ids.index(queries.ids[0])
    start_latent = latents.frame_rgb[latents.frames[row][0]][None].float()
    start, goal = queries.frames[queries.start_rows[:1]], queries.frames[queries.goal_rows[:1]]
    # the candidates' temperature the stage chose on val
    temperature = json.loads((scored / "baselines" / "nomad" / "train_report.json").read_text())[
        "candidate_temperature"
    ]
    result = NWMPlanner(nomad, world, temperature=temperature).plan(
        start, goal, start[0], goal[0], seed=query_seed(1, queries.ids[0])
    )
    candidates = nomad.plan(
        np.repeat(start, 16, axis=0),
        np.repeat(goal, 16, axis=0),
        seed=query_seed(1, queries.ids[0]),
        temperature=temperature,
    )
    # The world model conditions on the start frame it encodes itself: the cached latent of that frame.
    torch.testing.assert_close(WorldModelRollouts(world).encode(start[0]), start_latent, atol=1e-4, rtol=1e-4)
    plans = {
        r.message.method: r.message
        for r in ChannelReader(scored / "05_baselines.mcap").messages([channels.PLAN.topic])
        if r.message.id == queries.ids[0] and r.message.seed == 1
    }
    for n in (2, 4, 8, 16):  # the best of the first n candidates, as the stage planned it
        np.testing.assert_allclose(result.waypoints[n], candidates[int(np.argmin(result.distances[:n]))])
        np.testing.assert_allclose(
            [[w.x, w.y] for w in plans[f"nwm_nomad_x{n}"].waypoints_units], result.waypoints[n], atol=1e-5
        )
    assert plans["nwm_nomad_x16"].planning_latency_s > plans["nwm_nomad_x2"].planning_latency_s
    # Rolled out one after another (the paper's timing) or in one batch: the same noise in the same order, the same
    # frames.
    from swam_pipeline.datasets.actions import normalize_deltas, waypoints_to_deltas

    actions = torch.from_numpy(normalize_deltas(waypoints_to_deltas(candidates[:3]))).float()
    batched = WorldModelRollouts(world)(start_latent, actions, seed=5).last_frames
    sequential = WorldModelRollouts(world, rollout_batch=1)(start_latent, actions, seed=5).last_frames
    assert sequential.shape == batched.shape == (3, *world.image_size, 3)
    np.testing.assert_allclose(sequential.astype(int), batched.astype(int), atol=1)
    assert not np.array_equal(batched[0], batched[1])
    # A rollout holds the candidate actions clean: only the frames are denoised.
    given = torch.from_numpy(np.stack([nomad.plan(start, goal, seed=s)[0] for s in (0, 1)])).float()
    actions = torch.from_numpy(normalize_deltas(waypoints_to_deltas(given.double().numpy()))).float()
    out = denoise(
        world.model,
        make_sampler("ddim", world.training_scheduler, 3),
        start_latent.expand(2, -1, -1, -1),
        None,
        None,
        None,
        8,
        8,
        torch.Generator().manual_seed(0),
        given_actions=actions,
    )
    torch.testing.assert_close(out.actions, actions)
    assert (
        main(
            [
                "baselines",
                "--run-dir",
                str(scored),
                "--preset",
                "micro",
                "--world-model",
                str(scored / "ckpt"),
                "--force",
            ]
        )
        != 0
    )
    assert "not a world model" in capsys.readouterr().err


def test_baseline_weights_do_not_depend_on_earlier_random_draws(tmp_path):
    import torch

    run = micro_run(tmp_path, SMALL, "decode")
    weights = []
    for draws in (3, 1000):  # what earlier stages in the same process (`swam chain`) took from torch's generator
        torch.rand(draws)
        assert (
            main(
                [
                    "baselines",
                    "--run-dir",
                    str(run),
                    "--preset",
                    "micro",
                    "--methods",
                    "mean_path,gnm",
                    "--steps",
                    "2",
                    "--threads",
                    "1",
                    "--force",
                ]
            )
            == 0
        )
        weights.append(GNMPolicy.from_pretrained(run / "baselines" / "gnm").state_dict())
    for name, tensor in weights[0].items():
        torch.testing.assert_close(tensor, weights[1][name])


def test_nwm_cem_plans_straight_lines_and_nomad_samples_at_a_temperature_chosen_on_val(scored):
    plans = [
        r.message
        for r in ChannelReader(scored / "05_baselines.mcap").messages([channels.PLAN.topic])
        if r.message.method == "nwm_cem"
    ]
    assert len(plans) == 3
    for plan in plans:  # NWM's CEM draws one normalised delta repeated over the horizon
        deltas = np.array([[d.x, d.y] for d in plan.actions.deltas])
        np.testing.assert_allclose(deltas, np.repeat(deltas[:1], 8, axis=0), atol=1e-6)
    prior = json.loads((scored / "baselines" / "nwm_cem" / "prior.json").read_text())
    assert len(prior["mean"]) == 2 and all(s > 0 for s in prior["std"])
    trained = json.loads((scored / "baselines" / "nomad" / "train_report.json").read_text())
    nomad = NoMaDPolicy.from_pretrained(scored / "baselines" / "nomad")
    assert nomad.config.temperature == trained["temperature"]
    assert set(trained["temperature_val_ate"]) == {"0.0", "0.25", "0.5", "0.75", "1.0"}
    chosen = min(trained["temperature_val_ate"], key=trained["temperature_val_ate"].get)
    assert nomad.config.temperature == float(chosen)
    # Diffused standardised: the training set's statistics are in the model's config.
    assert nomad.config.action_std[0] < 0.5 and nomad.config.action_std != (1.0, 1.0)
    # At temperature 0 the sampler is deterministic whatever the seed.
    queries = load_planning_set(ChannelReader(scored / "01_decoded.mcap"), "test", tuple(nomad.config.image_size))
    first = (queries.frames[queries.start_rows[:1]], queries.frames[queries.goal_rows[:1]])
    np.testing.assert_allclose(
        nomad.plan(*first, seed=0, temperature=0.0), nomad.plan(*first, seed=5, temperature=0.0)
    )


def test_condition_diagnostics_measure_what_the_actions_read(scored):
    document = json.loads((scored / "scores.json").read_text())
    swam = document["diagnostics"]["swam"]
    assert swam["queries"] == 3 and set(swam["x0_ate"]) == {"t=T", "mid", "end"}
    assert swam["goal_replaced"] >= 0 and swam["start_goal_swapped"] >= 0
    assert "Do the actions read the conditions?" in (scored / "report.md").read_text()
    # The sensitivity is a ratio of plan changes to true changes: a planner that ignores its conditions scores 0.
    from swam_pipeline.evaluation.diagnostics import condition_diagnostics
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.planner import Planner

    planner = Planner.from_pretrained(scored / "ckpt")
    latents = load_segments(ChannelReader(scored / "03_latents.mcap"), "test")
    truth = np.stack([np.cumsum(np.ones((8, 2)) * (i + 1), axis=0) for i in range(len(latents))])
    deaf = planner.model.condition_encoder
    planner.model.condition_encoder = None  # the action tokens then see no start or goal through the encoder
    with torch.no_grad():
        for parameter in planner.model.parameters():
            parameter.zero_()  # and the backbone ignores everything: every plan is the same
    result = condition_diagnostics(planner, latents, list(range(len(latents))), truth, truth[:, ::-1].copy())
    planner.model.condition_encoder = deaf
    assert result["goal_replaced"] == pytest.approx(0.0, abs=1e-6) and result["start_goal_swapped"] == pytest.approx(
        0.0, abs=1e-6
    )


def test_vgar_given_the_predicted_frames_is_the_plan_itself(scored):
    from swam_pipeline.evaluation.diagnostics import condition_diagnostics
    from swam_pipeline.evaluation import mean_ate, plan_cached, true_waypoints
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.planner import Planner

    document = json.loads((scored / "scores.json").read_text())
    assert set(document["diagnostics"]["swam"]["vgar_frames_ate"]) == {"predicted", "blend", "true"}
    planner = Planner.from_pretrained(scored / "ckpt", action_source="vgar")
    latents = load_segments(ChannelReader(scored / "03_latents.mcap"), "test")
    rows = list(range(len(latents)))
    truth = true_waypoints(latents, rows)
    with torch.no_grad():
        result = condition_diagnostics(planner, latents, rows, truth)["vgar_frames_ate"]
        planned = plan_cached(planner, latents, rows)
    assert result["predicted"] == pytest.approx(mean_ate(planned, truth), abs=1e-4)
    # Other frames in the same slots give VGAR other tokens, hence other actions.
    assert result["true"] != pytest.approx(result["predicted"], abs=1e-6)
    assert result["blend"] != pytest.approx(result["predicted"], abs=1e-6)


def test_condition_encoder_ablations(scored, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(scored, run)
    for name in ("swam_no_condition_encoder", "condition_encoder_only"):  # as `make ablation` lays them out
        variant = run / "ablation" / name
        variant.mkdir(parents=True)
        for shared in ("01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "vae"):
            (variant / shared).symlink_to(f"../../{shared}")
    without = run / "ablation" / "swam_no_condition_encoder"
    assert (
        main(["train", "--run-dir", str(without), "--preset", "micro", "--threads", "1", "--no-condition-encoder"])
        == 0
    )
    assert main(["denoise", "--run-dir", str(without), "--steps", "2"]) == 0
    assert main(["refine", "--run-dir", str(without), "--method", "swam_no_condition_encoder", "--no-frames"]) == 0
    from swam_pipeline.planner import Planner

    assert Planner.from_pretrained(without / "ckpt").model.condition_encoder is None
    alone = run / "ablation" / "condition_encoder_only"
    assert (
        main(
            [
                "baselines",
                "--run-dir",
                str(alone),
                "--preset",
                "micro",
                "--methods",
                "condition_encoder_only",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    assert main(["score", "--run-dir", str(run)]) == 0
    document = json.loads((run / "scores.json").read_text())
    assert {"swam_no_condition_encoder", "condition_encoder_only"} <= set(document["methods"])
    assert document["methods"]["condition_encoder_only"]["queries"] == 3
    assert (
        "swam_no_condition_encoder" in document["diagnostics"]
        and "condition_encoder_only" in document["run"]["training"]
    )
    report = (run / "report.md").read_text().split("Table 5 analogue")[1]
    assert "condition_encoder_only" in report and "swam_no_condition_encoder" in report
    # The regressor trained again with another training seed (make ablation-seeds-condition_encoder_only): its row
    # becomes the mean over the two runs, with their std.
    again = alone / "seeds" / "1"
    again.mkdir(parents=True)
    for shared in ("01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "vae"):
        (again / shared).symlink_to(f"../../{shared}")
    train_again = ["baselines", "--run-dir", str(again), "--preset", "micro", "--methods", "condition_encoder_only"]
    assert main([*train_again, "--seed", "1", "--threads", "1"]) == 0
    assert main(["score", "--run-dir", str(run), "--no-frames"]) == 0
    regressor = json.loads((run / "scores.json").read_text())["methods"]["condition_encoder_only"]
    alone_ate = document["methods"]["condition_encoder_only"]["ate"]
    assert regressor["training_runs"] == ["0", "1"] and regressor["spread"] == "training runs"
    assert regressor["ate_runs"][0] == pytest.approx(alone_ate)
    assert regressor["ate_std"] == pytest.approx(abs(regressor["ate_runs"][1] - alone_ate) / 2**0.5)


def test_a_changed_rule_keeps_the_previous_rules_row_beside_the_new_one(scored, tmp_path):
    from swam_pipeline.baselines.nwm import PREVIOUS_RULE_METHOD

    run = tmp_path / "run"
    run.mkdir()
    (run / "01_decoded.mcap").symlink_to(scored / "01_decoded.mcap")
    argv = ["baselines", "--run-dir", str(run), "--models-from", str(scored), "--methods", "nomad,nwm_nomad"]
    argv += ["--preset", "micro", "--seeds", "2", "--sequential-timing", "0", "--threads", "1", "--force"]

    def plans(temperature: str) -> dict:
        assert main([*argv, "--candidate-temperature", temperature]) == 0
        return {
            (p.method, p.id, p.seed): [(w.x, w.y) for w in p.waypoints_units]
            for p in (r.message for r in ChannelReader(run / "05_baselines.mcap").messages(["/plan"]))
        }

    earlier = plans("1")  # the previous rule's temperature: no row beside
    assert not any(method == PREVIOUS_RULE_METHOD for method, _, _ in earlier)
    changed = plans("0.5")
    previous = {(i, seed): xy for (method, i, seed), xy in changed.items() if method == PREVIOUS_RULE_METHOD}
    assert {seed for _, seed in previous} == {0} and len(previous) == 3  # one sampling seed, every query
    # the row is the previous rule's plans themselves: x16 at temperature 1.0, query for query
    assert previous == {
        (i, 0): xy for (method, i, seed), xy in earlier.items() if method == "nwm_nomad_x16" and seed == 0
    }
    assert all(changed["nwm_nomad_x16", i, 0] != xy for (i, _), xy in previous.items())
    assert main(["score", "--run-dir", str(run), "--no-frames", "--no-diagnostics"]) == 0
    document = json.loads((run / "scores.json").read_text())
    assert document["methods"][PREVIOUS_RULE_METHOD]["seeds"] == [0]
    table = (run / "report.md").read_text().split("## Planning")[1].split("\n\n")[1].splitlines()
    rows = [line.split(" | ")[0].lstrip("| ") for line in table[2:]]
    assert rows[rows.index("nwm_nomad_x16") + 1].startswith(f"{PREVIOUS_RULE_METHOD} (previous rule: candidates at")
    assert "keep the previous rule's row beside the new one's" in (run / "report.md").read_text()


def test_every_choice_made_on_val_is_listed_with_the_val_figures_it_chose_by(scored):
    document = json.loads((scored / "scores.json").read_text())
    choices = {c["what"]: c for c in document["run"]["choices"]}
    planner = json.loads((scored / "ckpt" / "planner.json").read_text())
    source = choices["SWAM's action source"]
    assert source["chosen"] == planner["sampling"]["action_source"]
    assert source["val"]["ate"] == planner["action_source_choice"]["val_ate"]
    assert source["chosen"] == min(source["val"]["ate"], key=source["val"]["ate"].get)
    nomad = choices["NoMaD's sampling temperature"]
    assert str(nomad["chosen"]) == min(nomad["val"]["ate"], key=nomad["val"]["ate"].get)
    assert choices["training goals at several distances (GOAL_STEPS)"]["chosen"]["gnm"] == [6, 10]
    candidates = choices["NWM+NoMaD's candidate temperature"]
    assert f"{candidates['chosen']:g}" == min(candidates["val"]["ate"], key=candidates["val"]["ate"].get)
    assert f"at temperature {candidates['chosen']:g} (chosen on" in document["run"]["nwm_nomad"]
    report = (scored / "report.md").read_text()
    assert "## Choices made on val" in report and "| SWAM's action source | 0 |" in report


def test_the_python_api_scores_a_folder_of_plans_as_the_stage_does(scored):
    # docs/evaluation.md, "From Python"
    from swam_pipeline.evaluation import PlanSet, score_plans, scores_document

    decoded = ChannelReader(scored / "01_decoded.mcap")
    plan_sets = [
        PlanSet(name, [r.message for r in ChannelReader(scored / name).messages(["/plan"])])
        for name in ("05_plan.mcap", "05_baselines.mcap")
    ]
    document = scores_document(score_plans(decoded, plan_sets), {"dataset": "synthetic"})

    stage = json.loads((scored / "scores.json").read_text())
    assert set(document["methods"]) == set(stage["methods"])
    for name, method in stage["methods"].items():
        assert document["methods"][name]["ate"] == pytest.approx(method["ate"]), name
        assert document["methods"][name]["vs_swam"] == method["vs_swam"], name
    key = lambda row: (row["id"], row["method"], row["seed"], round(row["ate"], 9))  # noqa: E731
    assert sorted(map(key, document["per_query"])) == sorted(map(key, stage["per_query"]))


def test_the_python_api_trains_saves_loads_and_plans_with_a_baseline(scored, tmp_path):
    # docs/evaluation.md, "From Python"
    from swam_pipeline.baselines import load_baseline, load_planning_set, save_baseline, train_baseline
    from swam_pipeline.metrics import ate

    decoded = ChannelReader(scored / "01_decoded.mcap")
    training = load_planning_set(decoded, "train", (32, 32))  # the micro preset's image size
    val, test = load_planning_set(decoded, "val", (32, 32)), load_planning_set(decoded, "test", (32, 32))
    gnm, report = train_baseline("gnm", "micro", training, val)
    save_baseline(tmp_path / "gnm", gnm, report)
    planned = load_baseline("gnm", tmp_path / "gnm").plan(*test.images(0))
    print(f"gnm: {report['steps']} steps, test query 0 ATE {ate(planned[0], test.waypoints[0]):.3f}")

    assert planned.shape == (1, 8, 2) and np.isfinite(planned).all()
    assert report["steps"] == 20 and report["segments"] == len(training)
    np.testing.assert_allclose(planned, gnm.plan(*test.images(0)), atol=1e-6)  # the saved model is the trained one


def test_a_damaged_baseline_model_is_refused_before_it_plans(scored, tmp_path):
    """Every baseline's folder is stamped: its weights' size and SHA-256 checked by every reader (--models-from, a
    torchrun rank, navigate)."""
    import shutil

    from swam_pipeline.baselines import load_baseline
    from swam_pipeline.errors import InputError

    for name in ("gnm", "nomad"):
        copy = tmp_path / name
        shutil.copytree(scored / "baselines" / name, copy)
        weights = next(copy.rglob("*.safetensors"))
        data = bytearray(weights.read_bytes())
        data[len(data) // 2] ^= 0x40
        weights.write_bytes(bytes(data))
        with pytest.raises(InputError, match=f"{weights.name}: has changed since `swam baselines` wrote"):
            load_baseline(name, copy)
        load_baseline(name, scored / "baselines" / name)  # the whole one loads
