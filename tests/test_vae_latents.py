import dataclasses
import json

import numpy as np
import pytest
import torch
from diffusers import AutoencoderKLCogVideoX
from diffusers.models.autoencoders.autoencoder_kl_cogvideox import CogVideoXCausalConv3d

from conftest import micro_run
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.datasets.actions import normalize_deltas, segment_waypoints, waypoints_to_deltas
from swam_pipeline.datasets.gnm import GnmDataset
from swam_pipeline.datasets.specs import dataset_spec
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.tensors import from_tensor
from swam_pipeline.vae import VAE_PRESETS, check_frame_count, decode, encode, frames_to_tensor, load_vae, psnr
from swam_pipeline.world.config import CameraConfig, WorldConfig
from swam_pipeline.world.layout import WorldDatasetConfig

SMALL = WorldDatasetConfig(
    world=WorldConfig(camera=CameraConfig(width=32, height=24), frames_per_trajectory=12),
    train_trajectories=3,
    test_trajectories=2,
    queries=4,
)
MICRO = VAE_PRESETS["micro"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return micro_run(tmp_path_factory.mktemp("latents"), SMALL, "fit-vae", {"fit-vae": ["--steps", "3"]})


@pytest.mark.parametrize("ratio, frames, latent_frames", [(1, 1, 1), (1, 9, 9), (4, 1, 1), (4, 9, 3), (4, 17, 5)])
def test_round_trip_shapes(ratio, frames, latent_frames):
    vae = dataclasses.replace(MICRO, temporal_compression_ratio=ratio).build().eval()
    clip = np.random.default_rng(0).integers(0, 255, (2, frames, 32, 32, 3), dtype=np.uint8)
    latents = encode(vae, clip)
    assert latents.shape == (2, latent_frames, 4, 8, 8)
    assert decode(vae, latents).shape == (2, 3, frames, 32, 32)
    # The same numbers as diffusers' own calls, in its layout.
    with torch.no_grad():
        direct = vae.encode(frames_to_tensor(clip)).latent_dist.mode() * vae.config.scaling_factor
    torch.testing.assert_close(latents, direct.permute(0, 2, 1, 3, 4))


@pytest.mark.parametrize("frames", [5, 13, 2])
def test_wrong_frame_count_is_refused_for_4x_temporal_compression(frames):
    vae = dataclasses.replace(MICRO, temporal_compression_ratio=4).build()
    with pytest.raises(
        InputError, match=f"a clip of {frames} frames: a VAE with 4x temporal compression needs 8k \\+ 1 frames"
    ):
        check_frame_count(vae, frames)
    with pytest.raises(InputError):
        encode(vae, np.zeros((1, frames, 32, 32, 3), np.uint8))


def test_local_folder_loading(tmp_path):
    vae = MICRO.build().eval()
    vae.save_pretrained(tmp_path / "CogVideoX-like" / "vae")
    clip = np.random.default_rng(1).integers(0, 255, (1, 1, 32, 32, 3), dtype=np.uint8)
    for folder in (tmp_path / "CogVideoX-like", tmp_path / "CogVideoX-like" / "vae"):
        torch.testing.assert_close(encode(load_vae(folder), clip), encode(vae, clip))
    with pytest.raises(MissingResourceError, match="no VAE at .*nowhere.*CogVideoX-2b.*swam fit-vae"):
        load_vae(tmp_path / "nowhere")


def test_psnr_matches_scikit_image():
    metrics = pytest.importorskip("skimage.metrics")
    rng = np.random.default_rng(2)
    a = rng.integers(0, 255, (4, 16, 16, 3), dtype=np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-20, 20, a.shape), 0, 255).astype(np.uint8)
    assert psnr(b, a, 255.0) == pytest.approx(metrics.peak_signal_noise_ratio(a, b, data_range=255), rel=1e-12)


def test_fit_vae_writes_a_loadable_folder(run_dir, capsys):
    folder = run_dir / "vae"
    vae = AutoencoderKLCogVideoX.from_pretrained(folder)
    assert vae.config.latent_channels == 4 and vae.config.scaling_factor > 0
    report = json.loads((folder / "fit_report.json").read_text())
    assert report["steps"] == 3 and np.isfinite(report["rgb_psnr_db"]) and np.isfinite(report["depth_psnr_db"])
    assert main(["fit-vae", "--run-dir", str(run_dir), "--preset", "micro", "--steps", "3"]) == 0
    assert "up to date" in capsys.readouterr().err


def test_latents_stage(run_dir, mcapcheck):
    assert main(["latents", "--run-dir", str(run_dir)]) == 0
    output = run_dir / "03_latents.mcap"
    reader = ChannelReader(output)
    vae = load_vae(run_dir / "vae")
    frames = list(reader.messages([channels.LATENT_FRAME.topic]))
    segments = [r.message for r in reader.messages([channels.LATENT_SEGMENT.topic])]
    assert len(frames) == 5 * 12
    decoded = ChannelReader(run_dir / "01_decoded.mcap")
    expected = [r.message for r in decoded.messages([channels.SEGMENT.topic])]
    assert [s.segment.id for s in segments] == [s.id for s in expected]
    assert sum(s.segment.kind == Segment.QUERY and s.segment.split == "test" for s in segments) == 4
    assert sum(s.segment.kind == Segment.QUERY and s.segment.split == "val" for s in segments) > 0

    # A frame's latent is that frame alone through the VAE (stored as float16).
    images = {r.log_time_ns: r.message for r in decoded.messages([channels.CAMERA_IMAGE.topic])}
    from swam_pipeline.messages import decode_image

    first = frames[7]
    image = fit_to_size(decode_image(images[first.log_time_ns].data)[None], (32, 32))
    np.testing.assert_allclose(
        from_tensor(first.message.rgb).astype(np.float32), encode(vae, image[None])[0, 0].numpy(), atol=2e-2, rtol=1e-2
    )

    # Actions and goal positions from the dataset's own poses.
    dataset = GnmDataset(dataset_spec("synthetic"), run_dir.parent / "synthetic")
    for record in segments[:6] + segments[-3:]:
        trajectory = dataset.load(record.segment.episode)
        waypoints = segment_waypoints(trajectory.position, trajectory.yaw, record.segment.start_index, 8, 0.25)
        deltas = np.array([[d.x, d.y] for d in record.actions.deltas])
        np.testing.assert_allclose(deltas, normalize_deltas(waypoints_to_deltas(waypoints)), atol=1e-6)
        np.testing.assert_allclose([record.goal_position.x, record.goal_position.y], waypoints[-1], atol=1e-6)
        assert len(record.frame_stamps) == 9 and not record.rgb_clip.data
        assert from_timestamp(record.frame_stamps[0]) == from_timestamp(record.timestamp)
    mcapcheck(output)


def test_latent_shards_union_equals_single_run(run_dir):
    assert main(["latents", "--run-dir", str(run_dir), "--force"]) == 0
    single = ChannelReader(run_dir / "03_latents.mcap")
    whole = [(r.log_time_ns, r.message.SerializeToString()) for r in single.messages()]
    for k in range(2):
        assert main(["latents", "--run-dir", str(run_dir), "--shard", f"{k}/2"]) == 0
    parts = ChannelReader(run_dir / "03_latents.mcap")
    assert len(parts.paths) == 2
    assert sorted((r.log_time_ns, r.message.SerializeToString()) for r in parts.messages()) == sorted(whole)


def test_latents_with_a_4x_temporal_vae(run_dir, tmp_path):
    vae = dataclasses.replace(MICRO, temporal_compression_ratio=4).build()
    vae.save_pretrained(tmp_path / "vae4")
    run = tmp_path / "run"
    run.mkdir()
    for name in ("01_decoded.mcap", "02_depth.mcap"):
        (run / name).write_bytes((run_dir / name).read_bytes())
    assert main(["latents", "--run-dir", str(run), "--vae", str(tmp_path / "vae4")]) == 0
    segment = next(ChannelReader(run / "03_latents.mcap").messages([channels.LATENT_SEGMENT.topic])).message
    assert list(segment.rgb_clip.shape) == [3, 4, 8, 8] and list(segment.depth_clip.shape) == [3, 4, 8, 8]


def test_one_frame_fast_path_equals_diffusers_own_forward():
    fast = MICRO.build().eval()
    plain = AutoencoderKLCogVideoX.from_config(fast.config).eval()
    plain.load_state_dict(fast.state_dict())
    with torch.no_grad():
        for frames in (1, 3):
            clip = torch.randn(2, 3, frames, 32, 32)
            torch.testing.assert_close(
                fast.encode(clip).latent_dist.mean, plain.encode(clip).latent_dist.mean, atol=1e-5, rtol=1e-5
            )
            latents = plain.encode(clip).latent_dist.mean
            torch.testing.assert_close(fast.decode(latents).sample, plain.decode(latents).sample, atol=1e-5, rtol=1e-5)
    # The cache a one-frame clip leaves for a next chunk is diffusers' own.
    conv = fast.encoder.conv_in
    clip = torch.randn(2, 3, 1, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(conv(clip)[1], CogVideoXCausalConv3d.forward(conv, clip)[1], atol=0, rtol=0)
    # Gradients agree too (fit-vae trains through the fast path).
    clip = torch.randn(2, 3, 1, 32, 32)
    for model in (fast, plain):
        model.zero_grad()
        model.decode(model.encode(clip).latent_dist.mode()).sample.square().mean().backward()
    torch.testing.assert_close(
        fast.encoder.conv_in.conv.weight.grad, plain.encoder.conv_in.conv.weight.grad, atol=1e-6, rtol=1e-4
    )
