import json
import shutil

import numpy as np
import pytest
import torch

from conftest import micro_run, small_world
from stages.run_folder import STAGE_METADATA
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.messages import decode_image, depth_array
from swam_pipeline.planner import Planner
from swam_pipeline.model import SWAMTransformer
from swam_pipeline.model.data import load_segments
from swam_pipeline.sampling import RANKINGS, denoise, query_seed, sample_scores

SMALL = small_world(test_trajectories=2, queries=3)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return micro_run(tmp_path_factory.mktemp("plan"), SMALL, "refine")


def test_stages_write_plans_that_foxglove_reads(run_dir, mcapcheck):
    denoised = [r.message for r in ChannelReader(run_dir / "04_denoised.mcap").messages([channels.DENOISED.topic])]
    assert len(denoised) == 3 and all(d.sampler == "ddim" and d.steps == 4 and d.seed == 0 for d in denoised)
    assert list(denoised[0].rgb.shape) == [8, 4, 8, 8] and list(denoised[0].action_tokens.shape) == [8, 32]
    plan = ChannelReader(run_dir / "05_plan.mcap")
    counts = plan.topics()
    assert counts["/plan"] == counts["/plan/poses"] == counts["/plan/scene"] == counts["/plan/tf"] == 3
    assert counts["/plan/rgb"] == counts["/plan/depth"] == 3 * 8
    # Predicted frames are stamped at the frames they predict.
    frame_stamps = {from_timestamp(s) for d in denoised for s in d.frame_stamps}
    assert {r.log_time_ns for r in plan.messages([channels.PLAN_RGB.topic])} == frame_stamps
    first = next(plan.messages([channels.PLAN.topic])).message
    units = np.array([[w.x, w.y] for w in first.waypoints_units])
    metres = np.array([[w.x, w.y] for w in first.waypoints_m])
    np.testing.assert_allclose(metres, units * 0.25)
    for name in ("04_denoised.mcap", "05_plan.mcap"):
        mcapcheck(run_dir / name)


def test_denoising_is_deterministic_for_a_seed(run_dir, tmp_path):
    first = [
        r.message.SerializeToString(deterministic=True) for r in ChannelReader(run_dir / "04_denoised.mcap").messages()
    ]
    assert main(["denoise", "--run-dir", str(run_dir), "--steps", "4", "--force"]) == 0
    again = ChannelReader(run_dir / "04_denoised.mcap").messages()
    for before, record in zip(first, again):
        message = record.message
        reference = type(message).FromString(before)
        for sample in (message, reference):  # timings differ from run to run
            sample.denoise_seconds = 0
            del sample.time_breakdown[:]
        assert message == reference


def test_planner_api_agrees_with_the_stages(run_dir):
    planner = Planner.from_pretrained(run_dir / "ckpt", sampler="ddim", steps=4)
    plans = [r.message for r in ChannelReader(run_dir / "05_plan.mcap").messages([channels.PLAN.topic])]
    decoded = ChannelReader(run_dir / "01_decoded.mcap")
    depth = ChannelReader(run_dir / "02_depth.mcap")
    images = {r.log_time_ns: decode_image(r.message.data) for r in decoded.messages([channels.CAMERA_IMAGE.topic])}
    depths = {r.log_time_ns: depth_array(r.message) for r in depth.messages([channels.DEPTH_IMAGE.topic])}
    denoised = [r.message for r in ChannelReader(run_dir / "04_denoised.mcap").messages([channels.DENOISED.topic])]
    for sample, stage_plan in zip(denoised, plans):
        start, goal = from_timestamp(sample.timestamp), from_timestamp(sample.frame_stamps[-1])
        plan = planner.plan(
            images[start], images[goal], depths[start], depths[goal], seed=query_seed(sample.seed, sample.segment.id)
        )
        np.testing.assert_allclose(plan.actions, [[d.x, d.y] for d in stage_plan.actions.deltas], atol=1e-4)
        np.testing.assert_allclose(plan.waypoints_m, [[w.x, w.y] for w in stage_plan.waypoints_m], atol=1e-4)
        assert plan.rgb.shape == (8, 32, 32, 3) and plan.depth.shape == (8, 32, 32)
        assert set(plan.timings) == {"depth", "encode", "denoise", "vgar", "decode", "total"}
        # The checkpoint names its depth estimator: from RGB alone the planner estimates the depth the stages labelled.
        from_rgb = planner.plan(images[start], images[goal], seed=query_seed(sample.seed, sample.segment.id))
        np.testing.assert_allclose(from_rgb.actions, plan.actions, atol=1e-4)
    assert planner.depth_backend is not None and not planner.depth_backend.uses_shipped_depth
    without_estimator = Planner(planner.model, planner.vae, planner.training_scheduler, planner.spacing, steps=4)
    with pytest.raises(InputError, match="names no depth estimator"):
        without_estimator.plan(images[start], images[goal])


@pytest.mark.parametrize("ranking", RANKINGS)
def test_a_planner_with_several_samples_plans_with_the_one_its_ranking_picks(run_dir, ranking):
    segments = load_segments(ChannelReader(run_dir / "03_latents.mcap"), "test")
    batch = segments.batch(torch.tensor([0]))
    ends = [batch[key] for key in ("start_rgb", "goal_rgb", "start_depth", "goal_depth")]
    planner = Planner.from_pretrained(run_dir / "ckpt", steps=4, noise_scale=1.0, samples=3, ranking=ranking)
    chosen = planner.denoise_latents(*ends, seed=7)
    planner.samples = 1
    assert torch.equal(planner.denoise_latents(*ends, seed=7).actions, planner.denoise_latents(*ends, seed=7).actions)
    # The three samples as one batch from the same seed: the plan is the one the ranking scores lowest.
    every = denoise(
        planner.model,
        planner.make_sampler(),
        *[e.expand(3, *e.shape[1:]) for e in ends],
        planner.latent_frames,
        8,
        torch.Generator().manual_seed(7),
        noise_scale=1.0,
    )
    scores = sample_scores(every, batch["goal_rgb"], ranking)
    assert len(set(scores.tolist())) == 3, "distinct samples"
    torch.testing.assert_close(chosen.actions, every.actions[int(scores.argmin())][None])
    torch.testing.assert_close(chosen.rgb, every.rgb[int(scores.argmin())][None])
    with pytest.raises(InputError, match="ranking"):
        Planner.from_pretrained(run_dir / "ckpt", ranking="best")


def test_denoise_plans_with_several_samples_when_asked(run_dir, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    before = [r.message.actions for r in ChannelReader(copy / "04_denoised.mcap").messages([channels.DENOISED.topic])]
    assert main(["denoise", "--run-dir", str(copy), "--steps", "4", "--samples", "3", "--noise-scale", "1"]) == 0
    after = [r.message for r in ChannelReader(copy / "04_denoised.mcap").messages([channels.DENOISED.topic])]
    assert len(after) == len(before) and [a.actions for a in after] != before
    config = json.loads(ChannelReader(copy / "04_denoised.mcap").metadata(STAGE_METADATA)["config"])
    assert (config["samples"], config["ranking"]) == (3, "goal")


def test_corrupt_or_mismatched_checkpoints_give_clear_errors(run_dir, tmp_path, capsys):
    broken = tmp_path / "ckpt"
    shutil.copytree(run_dir / "ckpt", broken)
    (broken / "model" / "diffusion_pytorch_model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(InputError, match="has changed since `swam train` wrote"):  # its stamp tells first
        Planner.from_pretrained(broken)
    unstamped = tmp_path / "unstamped"
    shutil.copytree(broken, unstamped)
    (unstamped / "swam_stage.json").unlink()
    with pytest.raises(InputError, match="corrupt or incomplete checkpoint"):
        Planner.from_pretrained(unstamped)
    with pytest.raises(MissingResourceError, match="no SWAM checkpoint at"):
        Planner.from_pretrained(tmp_path / "nothing")
    # A VAE whose latents do not fit the model.
    from swam_pipeline.vae import VAE_PRESETS
    import dataclasses

    other = dataclasses.replace(VAE_PRESETS["micro"], latent_channels=8).build()
    other.save_pretrained(tmp_path / "vae8")
    with pytest.raises(InputError, match="expects 4-channel latents but the VAE makes 8-channel"):
        Planner.from_pretrained(run_dir / "ckpt", vae=tmp_path / "vae8")
    assert main(["denoise", "--run-dir", str(run_dir), "--ckpt", str(broken), "--force"]) == 2
    assert "its size or SHA-256 differs" in capsys.readouterr().err


def test_long_horizons_need_a_model_trained_on_several_lengths(run_dir, capsys):
    from swam_pipeline.planner import check_horizon

    # The run's model trained on 8-step segments only: refused with what to do, before any query is read.
    assert main(["denoise", "--run-dir", str(run_dir), "--horizon", "16"]) == 2
    assert "trained on 8-step segments only" in capsys.readouterr().err
    shape = SWAMTransformer.load_config_from_preset("micro")
    sincos = SWAMTransformer(**{**shape, "use_rotary_positional_embeddings": False})
    with pytest.raises(InputError, match="sincos positional embeddings"):
        check_horizon(sincos, 64)
    with pytest.raises(InputError, match="expected one of 8, 16, 32, 64"):
        check_horizon(sincos, 12)
    check_horizon(SWAMTransformer(**{**shape, "rope_base_frames": 8}), 64)
    up_to_16 = SWAMTransformer(**{**shape, "rope_base_frames": 8, "longest_horizon": 16})
    check_horizon(up_to_16, 16)
    with pytest.raises(InputError, match="segments of up to 16 steps"):
        check_horizon(up_to_16, 32)
    check_horizon(sincos, 8)


def test_a_model_trained_on_several_spacings_plans_in_the_robots(run_dir, tmp_path, capsys):
    mixed = tmp_path / "ckpt"
    shutil.copytree(run_dir / "ckpt", mixed)
    info = json.loads((mixed / "planner.json").read_text())
    (mixed / "planner.json").write_text(json.dumps({**info, "metric_waypoint_spacings": [0.12, 0.25, 0.72]}))
    assert main(["live", "--ckpt", str(mixed), "--no-record", "--duration", "1"]) == 2
    assert "give --spacing" in capsys.readouterr().err
    assert Planner.from_pretrained(mixed, spacing=0.12).spacing == 0.12
    assert Planner.from_pretrained(run_dir / "ckpt").spacing == info["metric_waypoint_spacing"]


def test_precision_is_fp32_on_the_cpu_and_bf16_on_cuda_unless_told():
    from swam_pipeline.precision import resolve_precision

    assert resolve_precision("auto", "cpu") == "fp32" and resolve_precision("auto", "cuda:1") == "bf16"
    assert resolve_precision("tf32", "cpu") == "fp32" and resolve_precision("tf32", "cuda") == "tf32"
    assert resolve_precision("bf16", "cpu") == "bf16"
    with pytest.raises(InputError, match="precision 'fp16'"):
        resolve_precision("fp16", "cpu")


def _bf16_against_fp32(run_dir, device: str) -> float:
    """The largest difference of a bf16 plan's actions from the fp32 plan's, for the first test query."""
    segments = load_segments(ChannelReader(run_dir / "03_latents.mcap"), "test")
    batch = segments.batch(torch.tensor([0]), device)
    plans = {}
    for precision in ("fp32", "bf16"):
        planner = Planner.from_pretrained(run_dir / "ckpt", steps=4, device=device, precision=precision)
        assert planner.precision == precision
        denoised = planner.denoise_latents(
            batch["start_rgb"], batch["goal_rgb"], batch["start_depth"], batch["goal_depth"], seed=0
        )
        assert denoised.actions.dtype == torch.float32 and torch.isfinite(denoised.actions).all()
        plans[precision] = planner.refine(denoised.actions, denoised.action_tokens, denoised.visual_tokens)
    return float(np.abs(plans["bf16"] - plans["fp32"]).max())


def test_a_bf16_plan_stays_near_the_fp32_plan_on_the_cpu(run_dir):
    assert _bf16_against_fp32(run_dir, "cpu") < 0.1  # normalised actions in [-1, 1]


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_a_bf16_plan_stays_near_the_fp32_plan_on_cuda(run_dir):
    assert _bf16_against_fp32(run_dir, "cuda") < 0.1


def test_denoise_takes_a_precision_into_its_fingerprint(run_dir, tmp_path):
    from stages.run_folder import read_run_file

    assert main(["denoise", "--run-dir", str(run_dir), "--steps", "4", "--precision", "fp32"]) == 0  # up to date
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    assert main(["denoise", "--run-dir", str(copy), "--steps", "4", "--precision", "bf16"]) == 0
    provenance = read_run_file(copy / "04_denoised.mcap").metadata(STAGE_METADATA)
    assert json.loads(provenance["config"])["precision"] == "bf16"
