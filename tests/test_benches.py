"""Every bench starts on the default run, here a micro run of the mix's shape (two styles, two waypoint spacings) in
its place; the benches that choose settings read the val queries only; the one stage that reads test is score."""

import swam_pipeline  # noqa: F401

import importlib.util
import json

import numpy as np
import pytest

from conftest import ROOT, micro_mix_run, micro_run, small_world
from stages.cli import main
from swam_pipeline.datasets.splits import HELD_OUT_ENV, HeldOutSplitError

SMALL = small_world(test_trajectories=2, queries=3)


def _bench(name: str, default_run=None):
    """The bench's module; with `default_run`, loaded as if that folder were the default run (`make pipeline`'s)."""
    import stages.run_folder

    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    default = stages.run_folder.DEFAULT_RUN_DIR
    stages.run_folder.DEFAULT_RUN_DIR = default_run or default
    try:
        spec.loader.exec_module(module)
    finally:
        stages.run_folder.DEFAULT_RUN_DIR = default
    return module


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """The default run's shape at micro size, trained: every bench below starts on it without --run-dir."""
    return micro_mix_run(tmp_path_factory.mktemp("benches"), "train")


@pytest.mark.parametrize(
    "name, argv",
    [
        ("bench_samplers", ["--settings", "ddim:2:leading", "ddim:2:trailing"]),
        ("bench_temperature", ["--scales", "0,1"]),
        ("bench_ranking", ["--samples", "2", "--scales", "1", "--time-queries", "1"]),
    ],
)
def test_choosing_benches_never_open_the_test_split(run_dir, monkeypatch, name, argv):
    bench = _bench(name, run_dir)
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    results = bench.main(argv)
    # bench_samplers scores each setting's plans twice: VGAR's actions and the diffusion's own; bench_ranking reports
    # the ATEs and the timings
    assert len(results) == (4 if name == "bench_samplers" else 2) and all(
        value is not None for value in results.values()
    )
    monkeypatch.setenv(HELD_OUT_ENV, "val")  # the guard is live: the same bench with val held out fails
    with pytest.raises(HeldOutSplitError):
        bench.main(argv)


def test_the_frames_bench_trains_and_measures_on_val_only(run_dir, monkeypatch):
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    argv = ["--preset", "micro", "--steps", "2", "--queries", "2", "--set", "frame_prior='blend'"]
    summary = _bench("bench_frames", run_dir).main(argv)
    final = summary["history"][-1]
    assert final["step"] == 2 and summary["set"] == {"frame_prior": "blend"}
    assert all(
        np.isfinite(final[key])
        for key in ("goal_psnr@T", "x0_mse@999", "psnr[ddim5t]", "ate[diffusion]", "sensitivity[goal_replaced]")
    )
    assert summary["floors"]["blend"] > 0 and summary["vae_goal_psnr"] > 0


def test_fitting_and_training_never_read_the_test_split(tmp_path, monkeypatch):
    run = micro_run(tmp_path, SMALL, "latents")
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    for argv in (
        ["fit-depth", "--run-dir", str(run), "--preset", "micro", "--force"],
        ["fit-vae", "--run-dir", str(run), "--preset", "micro", "--steps", "2", "--force"],
        ["train", "--run-dir", str(run), "--preset", "micro", "--threads", "1"],
    ):
        assert main(argv) == 0, argv
    with pytest.raises(HeldOutSplitError):  # and planning the test queries does read them
        main(["denoise", "--run-dir", str(run), "--steps", "2"])


def test_a_training_budget_sets_the_steps_and_a_resumed_run_keeps_them(tmp_path):
    import json

    run = micro_run(tmp_path, SMALL, "latents")
    assert (
        main(["train", "--run-dir", str(run), "--preset", "micro", "--threads", "1", "--budget-minutes", "0.02"]) == 0
    )
    trained = json.loads((run / "ckpt" / "train_report.json").read_text())
    assert (
        trained["budget_s"] == pytest.approx(1.2)
        and trained["steps"] >= 23
        and trained["samples_seen"] == trained["steps"] * 4
    )
    assert json.loads((run / "ckpt" / "train_config.json").read_text())["steps"] == trained["steps"]
    assert (
        main(["train", "--run-dir", str(run), "--preset", "micro", "--threads", "1", "--budget-minutes", "0.02"]) == 0
    )  # up to date
    assert json.loads((run / "ckpt" / "train_report.json").read_text())["steps"] == trained["steps"]


def test_the_memory_bench_computes_the_table_from_the_published_configs():
    rows = _bench("bench_memory").main(["--lora-rank", "8"])
    assert [row["model"] for row in rows] == ["CogVideoX-2b"] * 3 + ["CogVideoX-5b"] * 3
    full, checkpointed, lora = rows[3:]
    assert 5_000 < full["parameters_m"] < 6_000  # CogVideoX-5b and SWAM's modules
    assert full["states_gib"] == checkpointed["states_gib"] > 80  # fp32 weights, gradients and Adam: 16 bytes each
    assert lora["states_gib"] < full["states_gib"] / 5 and lora["trained_m"] < full["parameters_m"] / 10
    assert checkpointed["activations_gib"] < full["activations_gib"]
    # 5b at 13 latent frames: 17,558 tokens of 3,072 channels, one bf16 block input kept by each of 42 layers
    bf16_block_inputs = (13 * 30 * 45 + 8) * 3072 * 2 * 42 / 1024**3
    assert bf16_block_inputs < checkpointed["activations_gib"] < bf16_block_inputs + 3


def test_the_memory_bench_allocates_random_weights_once_on_the_device():
    from diffusers import CogVideoXTransformer3DModel

    import torch

    from swam_pipeline.model import BACKBONE_KEYS, SWAMTransformer, swam_from_cogvideox

    shape = SWAMTransformer.load_config_from_preset("micro")
    config = {k: v for k, v in shape.items() if k in BACKBONE_KEYS}
    config |= dict(in_channels=4, out_channels=4, use_rotary_positional_embeddings=False)
    model = _bench("bench_memory").build(config, "cpu")
    assert all(p.device.type == "cpu" and torch.isfinite(p).all() for p in model.parameters())
    assert any(p.abs().max() > 0 for p in model.backbone.transformer_blocks.parameters())
    eager = swam_from_cogvideox(CogVideoXTransformer3DModel(**config))
    torch.testing.assert_close(model.backbone.patch_embed.pos_embedding, eager.backbone.patch_embed.pos_embedding)


def test_the_frame_ceiling_bench_scores_the_runs_models_on_val_and_training_segments(run_dir, monkeypatch):
    assert main(["train", "--run-dir", str(run_dir), "--preset", "micro", "--world-model", "--threads", "1"]) == 0
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    results = _bench("bench_frame_ceiling", run_dir).main(["--queries", "2"])
    for split in ("val", "train"):
        rows = results[split]["rows"]
        assert results[split]["queries"] == 2 and len(rows) == 8
        assert all(np.isfinite(scores["psnr"]) for scores in rows.values())
        # Decoding the true latents is the ceiling of the models' frames, decoded by the same VAE.
        ceiling = rows["VAE reconstruction of the true frames (ceiling)"]["psnr"]
        models = [scores["psnr"] for name, scores in rows.items() if name.startswith(("SWAM", "world model"))]
        assert len(models) == 4 and all(ceiling > psnr for psnr in models)


@pytest.mark.parametrize("method", ["encoder", "transformer"])
def test_the_action_pathway_bench_regresses_from_start_and_goal_on_val_only(run_dir, monkeypatch, method):
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    argv = ["--preset", "micro", "--method", method, "--queries", "2", "--eval-every", "1"]
    summary = _bench("bench_action_pathway", run_dir).main([*argv, "--set", "budget_s=0", "steps=2"])
    final = summary["history"][-1]
    assert final["step"] == 2 and np.isfinite(final["val_ate"]) and final["goal_replaced"] >= 0
    assert len(summary["history"]) == (1 if method == "encoder" else 2) and summary["mean_path_ate"] > 0


def test_the_action_pathway_bench_scores_a_runs_own_models_on_val_and_training_segments(run_dir, monkeypatch, capsys):
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    summary = _bench("bench_action_pathway", run_dir).main(["--method", "run", "--queries", "2"])
    scored = summary["history"][0]
    # The micro run has SWAM's checkpoint and no ablations: those are named as skipped, not scored.
    assert set(scored) == {"swam", "swam: its encoder's own head"}
    assert all(np.isfinite(value) for scores in scored.values() for value in scores.values())
    assert "swam_no_condition_encoder: no checkpoint at" in capsys.readouterr().out


@pytest.mark.parametrize("method", ["gnm", "nomad"])
def test_the_goal_reading_bench_trains_each_lever_and_controls_on_val_only(run_dir, monkeypatch, tmp_path, method):
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    argv = ["--method", method, "--preset", "micro", "--steps", "2", "--goal-steps", "6,10"]
    rows = _bench("bench_goal_reading", run_dir).main([*argv, "--out", str(tmp_path / "rows.jsonl")])
    assert [row["variant"] for row in rows] == ["plain", "rescaled", "mirror", "rescaled+mirror"]
    assert {row["method"] for row in rows} == {method}
    plain, rescaled, mirror, both = rows
    assert rescaled["segments"] > plain["segments"] and mirror["segments"] == 2 * plain["segments"]
    assert both["segments"] == 2 * rescaled["segments"]
    for row in rows:
        assert all(np.isfinite(row[key]) for key in ("val_ate", "val_ate_goal_replaced", "training_ate"))
        assert row["mean_path_val_ate"] > 0 and row["probe_r2_distance"] <= 1
        # each val query's ATE, by id, for paired comparisons: they average to the row's val ATE
        assert all("/" in query for query in row["val_query_ates"])
        assert np.mean(list(row["val_query_ates"].values())) == pytest.approx(row["val_ate"], abs=1e-5)
    assert len((tmp_path / "rows.jsonl").read_text().splitlines()) == 4


@pytest.mark.parametrize("fusion", ["early", "correlation"])
def test_the_goal_reading_bench_trains_other_fusions_and_reads_the_estimated_depth(
    run_dir, monkeypatch, tmp_path, fusion
):
    from swam_pipeline.baselines import GNMPolicy, load_planning_set
    from swam_pipeline.mcap_io import ChannelReader

    monkeypatch.setenv(HELD_OUT_ENV, "test")
    argv = ["--preset", "micro", "--steps", "2", "--variants", "plain", "--depth", "--model", f"fusion={fusion}"]
    (row,) = _bench("bench_goal_reading", run_dir).main([*argv, "--out", str(tmp_path / "rows.jsonl")])
    assert row["model"] == {"fusion": fusion} and row["depth"] and np.isfinite(row["val_ate"])
    decoded, depth = ChannelReader(run_dir / "01_decoded.mcap"), ChannelReader(run_dir / "02_depth.mcap")
    rgb, rgbd = (load_planning_set(decoded, "val", (32, 32), depth=d) for d in (None, depth))
    np.testing.assert_array_equal(rgbd.frames[..., :3], rgb.frames)
    assert rgbd.frames.shape[-1] == 4 and rgbd.frames[..., 3].std() > 0  # the estimated depth, not a constant
    model = GNMPolicy(
        in_channels=4, widths=(8, 16, 16, 16), head_width=16, hidden=32, image_size=(32, 32), fusion=fusion
    )
    assert model.plan(rgbd.frames[rgbd.start_rows], rgbd.frames[rgbd.goal_rows]).shape == (len(rgbd), 8, 2)
    model.save_pretrained(tmp_path / "gnm")
    assert GNMPolicy.from_pretrained(tmp_path / "gnm").config.fusion == fusion


def test_the_goal_reading_bench_trains_on_fewer_trajectories_of_another_run_never_on_val(
    run_dir, monkeypatch, tmp_path
):
    from swam_pipeline.baselines.data import load_planning_set
    from swam_pipeline.mcap_io import ChannelReader

    monkeypatch.setenv(HELD_OUT_ENV, "test")
    decoded = ChannelReader(run_dir / "01_decoded.mcap")
    val_episodes = {s.episode for s in load_planning_set(decoded, "val", (32, 32)).segments}
    training = load_planning_set(decoded, "train", (32, 32))
    episodes = sorted({s.episode for s in training.segments})
    # the val trajectories are not training ones here: another run sharing them by name is what the guard is for
    assert val_episodes and not val_episodes & set(episodes)
    held_out = frozenset(episodes[:1])
    kept = load_planning_set(decoded, "train", (32, 32), exclude_episodes=held_out)
    assert {s.episode for s in kept.segments} == set(episodes) - held_out
    argv = ["--train-run", str(run_dir), "--preset", "micro", "--steps", "2"]
    argv += ["--variants", "plain", "--train-trajectories", "1,all", "--out", str(tmp_path / "r.jsonl")]
    fewer, every = _bench("bench_goal_reading", run_dir).main(argv)
    assert (fewer["training_trajectories"], every["training_trajectories"]) == (1, len(episodes))
    assert fewer["segments"] < every["segments"] == len(training)
    with pytest.raises(SystemExit):
        _bench("bench_goal_reading", run_dir).main([*argv[:-4], "--train-trajectories", str(len(episodes) + 1)])


def test_training_segments_with_goals_further_ahead_and_mirrored(run_dir):
    from swam_pipeline.baselines.data import load_planning_set, mirrored
    from swam_pipeline.mcap_io import ChannelReader

    decoded = ChannelReader(run_dir / "01_decoded.mcap")
    plain = load_planning_set(decoded, "train", (32, 32))
    both = load_planning_set(decoded, "train", (32, 32), goal_steps=(4, 16))  # 12-frame trajectories: no 16
    assert set(plain.ids) < set(both.ids) and not any(name.endswith("@16") for name in both.ids)
    for row, name in enumerate(both.ids):
        if name.endswith("@4"):
            assert both.goal_rows[row] - both.start_rows[row] == 4
            # 4 frames in 8 steps: step 2j is where the 8-step segment from the same start is at frame j
            same_start = plain.ids.index(name.removesuffix("@4"))
            np.testing.assert_allclose(both.waypoints[row][1::2], plain.waypoints[same_start][:4], atol=1e-9)
    assert sum(name.endswith("@4") for name in both.ids) == len(plain)
    assert both.with_goal_steps().ids == plain.ids
    nearer = both.with_goal_steps((4,))
    assert nearer.ids == both.ids and nearer.frames is both.frames
    np.testing.assert_array_equal(both.with_goal_steps().waypoints, plain.waypoints)
    flipped = mirrored(plain)
    assert len(flipped) == 2 * len(plain)
    np.testing.assert_array_equal(
        flipped.frames[flipped.start_rows[len(plain)]], plain.frames[plain.start_rows[0]][:, ::-1]
    )
    np.testing.assert_allclose(flipped.waypoints[len(plain)], plain.waypoints[0] * [1, -1])


def test_the_goal_reading_probe_finds_a_linear_target_and_nothing_in_noise():
    ridge_r2 = _bench("bench_goal_reading").ridge_r2
    rng = np.random.default_rng(0)
    features, held_out = rng.normal(size=(500, 20)), rng.normal(size=(200, 20))
    features[:, 3] = 0.0  # a dead unit, live on the held-out rows
    features[:, 4] = 0.0
    features[:3, 4] = 1e-3  # a unit nearly dead on the training rows, fully alive on the held-out ones
    held_out[:, 4] *= 10.0
    targets = np.stack([2 * features[:, 0] + 0.1 * rng.normal(size=500), rng.normal(size=500)], 1)
    held_out_targets = np.stack([2 * held_out[:, 0], rng.normal(size=200)], 1)
    linear, noise = ridge_r2(features, targets, held_out, held_out_targets)
    assert linear > 0.99 and -0.1 < noise < 0.05


def test_the_live_bench_starts_on_the_default_run_and_passes_a_mix_checkpoint_its_spacing(tmp_path):
    import json
    import subprocess

    from stages.cli import build_parser

    bench = _bench("bench_live")
    run_dir = subprocess.run(
        ["make", "-s", "-f", str(ROOT / "Makefile"), "--eval", "print-run:\n\t@echo $(RUN_DIR)", "print-run"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    for name in ("bench_live_soak", "bench_live"):
        defaults = _bench(name).parse_args([])
        assert defaults.ckpt == ROOT / run_dir / "ckpt" and defaults.decoded == ROOT / run_dir / "01_decoded.mcap"
    from stages.run_folder import DEFAULT_RUN_DIR

    assert DEFAULT_RUN_DIR == ROOT / run_dir
    # every bench that takes a run folder defaults to that one
    import ast

    for path in sorted((ROOT / "bench").glob("bench_*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Call)
                and getattr(node.func, "attr", None) == "add_argument"
                and node.args
                and getattr(node.args[0], "value", None) == "--run-dir"
            ):
                default = next((k.value for k in node.keywords if k.arg == "default"), None)
                assert isinstance(default, ast.Name) and default.id == "DEFAULT_RUN_DIR", path.name
    args = bench.parse_args([])
    (tmp_path / "planner.json").write_text(json.dumps({"metric_waypoint_spacings": [0.25, 0.38]}))
    passed = bench.live_arguments(args, tmp_path)
    assert passed[passed.index("--spacing") + 1] == "0.25"
    assert "--spacing" not in bench.live_arguments(args, tmp_path / "single")  # one spacing: the checkpoint's own
    live = build_parser("live").parse_args(["live", "--ckpt", str(tmp_path), "--listen", "tcp/127.0.0.1:1", *passed])
    assert live.spacing == 0.25 and live.no_record


def test_the_budget_bench_trains_every_method_from_scratch_and_chooses_what_the_pipeline_chooses_on_val(run_dir):
    assert _bench("bench_budget", run_dir).main(["--preset", "micro", "--minutes", "0.003", "--queries", "2"]) == 0
    document = json.loads((run_dir / "budget.json").read_text())
    assert set(document["methods"]) == {"swam", "gnm", "nomad", "nwm_nomad_x16"}
    points = {method: points for method, (points,) in document["methods"].items()}
    assert all(np.isfinite(p["val_ate"]) and np.isfinite(p["test_ate"]) and p["steps"] > 0 for p in points.values())
    assert points["swam"]["action_source"] in ("diffusion", "vgar")
    assert points["nwm_nomad_x16"]["candidate_temperature"] in (0.25, 0.5, 1.0)


def test_the_stamp_bench_hashes_a_real_file_and_prints_its_rate(capsys):
    _bench("bench_stamp").main(["--gb", "0.01"])
    printed = capsys.readouterr().out
    assert "stamp (checkpoint write): 0.0 GB" in printed and "GB/s" in printed and "float32 (22.7 GB)" in printed


def test_the_swam_routes_bench_trains_on_a_subset_of_the_routes_and_scores_val(run_dir, tmp_path):
    argv = [
        arg for style in ("outdoor", "indoor") for arg in ("--world-dir", str(run_dir.parent / f"synthetic_{style}"))
    ]
    argv += ["--per-style", "1", "--preset", "micro", "--steps", "2", "--queries", "2"]
    argv += ["--work", str(tmp_path / "work")]
    rows = _bench("bench_swam_routes", run_dir).main([*argv, "--out", str(tmp_path / "rows.jsonl")])
    (row,) = rows
    assert row["training_trajectories"] == 2 and row["steps"] == 2 and row["queries"] >= 2  # one a style
    for key in ("val_ate_diffusion", "val_ate_vgar", "val_ate_diffusion_goal_replaced", "val_ate_vgar_goal_replaced"):
        assert np.isfinite(row[key]) and row[key] > 0, key
    for source in ("diffusion", "vgar"):
        ates = row[f"val_query_ates_{source}"]
        assert len(ates) == row["queries"] and all("/" in query for query in ates)
        assert np.mean(list(ates.values())) == pytest.approx(row[f"val_ate_{source}"], abs=1e-5)
    assert json.loads((tmp_path / "rows.jsonl").read_text()) == row
    for style in ("outdoor", "indoor"):
        trained = tmp_path / "work" / "per_style_1" / "worlds" / f"synthetic_{style}" / "data_splits/synthetic/train"
        assert len((trained / "traj_names.txt").read_text().split()) == 1
    with pytest.raises(SystemExit, match="exists"):  # nothing of an earlier run is replaced
        _bench("bench_swam_routes", run_dir).main([*argv, "--out", str(tmp_path / "rows.jsonl")])


def test_goals_replaced_gives_each_query_the_next_ones_goal():
    import torch

    from swam_pipeline.evaluation.cached import goals_replaced
    from swam_pipeline.model.data import LatentSegments

    frames = [torch.tensor([3 * i, 3 * i + 1, 3 * i + 2]) for i in range(3)]
    segments = LatentSegments(
        ["a", "b", "c"],
        torch.zeros(9, 1, 1, 1),
        torch.zeros(9, 1, 1, 1),
        frames,
        [],
        torch.zeros(3, 2),
        torch.ones(3),
        None,
        None,
        [0, 0, 0],
    )
    replaced = goals_replaced(segments, [0, 2])
    assert [f.tolist() for f in replaced.frames] == [[0, 1, 8], [3, 4, 5], [6, 7, 2]]
    assert [f.tolist() for f in segments.frames] == [[0, 1, 2], [3, 4, 5], [6, 7, 8]]  # the original untouched


def test_the_val_rows_comparison_pairs_queries_over_training_runs(tmp_path):
    rng = np.random.default_rng(0)
    queries = [f"outdoor_{t:05d}/{s}" for t in range(30) for s in (0, 4)]
    difficulty = rng.uniform(0.5, 2.0, len(queries))
    rows = []
    for seed in range(3):
        for world, offset in (("540x40", 0.0), ("1080x20", -0.2), ("copy", 0.0)):
            ates = difficulty + offset + rng.normal(0, 0.02, len(queries))
            row = {"method": "gnm", "training_world": world, "seed": seed}
            rows.append(row | {"val_query_ates": dict(zip(queries, ates.round(6).tolist()))})
    path = tmp_path / "rows.jsonl"
    path.write_text("\n".join(json.dumps(row) for row in rows) + "\n")
    lines = _bench("compare_val_rows").main([str(path), "--against", "540x40"])
    assert lines[0].startswith("gnm, 540x40: ") and "(3 runs: " in lines[0]
    (lower,) = [line for line in lines if line.startswith("gnm, 1080x20 - 540x40: -0.2")]
    assert lower.endswith(": lower") and "runs [3, 3]" in lower
    (tie,) = [line for line in lines if line.startswith("gnm, copy - 540x40:")]
    assert tie.endswith(": tie")
    path.write_text(json.dumps({"method": "gnm", "training_world": "540x40", "seed": 0}) + "\n")
    with pytest.raises(SystemExit, match="rows.jsonl:1: no val_query_ates"):
        _bench("compare_val_rows").main([str(path)])


def test_the_study_levers_bench_trains_each_setting_by_the_rule_on_val_only(run_dir, monkeypatch, tmp_path):
    bench = _bench("bench_study_levers", run_dir)
    monkeypatch.setenv(HELD_OUT_ENV, "test")
    settings = ["--setting", "preset", "--setting", "pairs4=--condition-batch-size 4"]
    rule = ["--max-examples", "120", "--check-every", "40", "--out", str(tmp_path / "levers.jsonl")]
    rows = bench.main(["--run-dir", str(run_dir), "--preset", "micro", *settings, *rule])
    assert [row["setting"] for row in rows] == ["preset", "pairs4"]
    assert [row["training"]["steps"] for row in rows] == [10, 15]  # 120 examples of 4 clips and 8 or 4 pairs a step
    assert all(len(row["val_query_ates"]) == row["queries"] and len(row["val_curve"]) == 3 for row in rows)
    assert len((tmp_path / "levers.jsonl").read_text().splitlines()) == 2


def test_the_train_step_bench_splits_a_step_and_counts_its_flops(run_dir):
    swam, gnm = _bench("bench_train_step", run_dir).main(
        ["--run-dir", str(run_dir), "--preset", "micro", "--steps", "2"]
    )
    assert swam["examples_per_step"] == 80 and swam["flops_per_step"] > 0 and gnm["flops_per_step"] > 0
    assert swam["phases_s"]["step"] >= swam["phases_s"]["backward"] > 0
    assert {"condition encoder", "block 0: attention", "block 0: MLP"} <= set(swam["forward_parts_s"])
