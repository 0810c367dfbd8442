import dataclasses
import json

import pytest
import torch
from diffusers import CogVideoXTransformer3DModel

from conftest import ROOT
from stages.cli import main
from swam_pipeline.errors import InputError
from swam_pipeline.model import SWAMTransformer, init_difference, swam_from_cogvideox
from swam_pipeline.model.training import TRAIN_PRESETS, draw_action_timesteps
from swam_pipeline.model.vgar import VGAR


def _random_cogvideox(rotary: bool, in_channels: int = 4) -> CogVideoXTransformer3DModel:
    torch.manual_seed(0)
    model = CogVideoXTransformer3DModel(
        num_attention_heads=2,
        attention_head_dim=16,
        in_channels=in_channels,
        out_channels=4,
        time_embed_dim=32,
        text_embed_dim=24,
        num_layers=2,
        sample_width=8,
        sample_height=8,
        sample_frames=9,
        temporal_compression_ratio=4,
        use_rotary_positional_embeddings=rotary,
    )
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.05)
    return model


@pytest.mark.parametrize(
    "rotary, in_channels", [(True, 4), (False, 4), (True, 8)], ids=["rotary-t2v", "sincos-t2v", "rotary-i2v"]
)
def test_swam_starts_as_the_pretrained_cogvideox(rotary, in_channels):
    backbone = _random_cogvideox(rotary, in_channels)
    model = swam_from_cogvideox(backbone)
    assert init_difference(backbone, model) == 0.0
    # The check can fail: a new module that is not at zero changes the output, and so does any
    # difference in the shared weights.
    with torch.no_grad():
        model.action_embedding[-1].bias.normal_(0.0, 5.0)
    assert init_difference(backbone, model) > 1e-6
    with torch.no_grad():
        model.backbone.proj_out.bias.add_(1e-3)
    assert init_difference(backbone, model) > 1e-5


PUBLISHED = sorted((ROOT / "tests" / "data" / "cogvideox").glob("*.json"))
# What the CPUs can run: the published configuration with every structural setting kept (positions, patch, text
# length, frame count, interpolation scales, channels) and the widths, depth and latent size cut down.
SMALLER = dict(
    num_layers=1, num_attention_heads=2, text_embed_dim=32, time_embed_dim=32, sample_height=8, sample_width=12
)


def _published_cogvideox(path) -> CogVideoXTransformer3DModel:
    config = {k: v for k, v in json.loads(path.read_text()).items() if not k.startswith("_")}
    torch.manual_seed(0)
    model = CogVideoXTransformer3DModel(**{**config, **SMALLER})
    with torch.no_grad():
        for tensor in [*model.parameters(), *model.buffers()]:
            tensor.normal_(0.0, 0.05)  # learned positions (5b-I2V) too: the check must see that they are carried over
    return model


@pytest.mark.parametrize("path", PUBLISHED, ids=[p.stem for p in PUBLISHED])
def test_swam_starts_as_each_published_cogvideox(path):
    backbone = _published_cogvideox(path)
    model = swam_from_cogvideox(backbone)
    assert init_difference(backbone, model) < 1e-5
    if backbone.config.use_learned_positional_embeddings:
        # SWAM keeps the first `horizon` text positions (its action tokens) and every video position.
        horizon, text = model.config.horizon, backbone.config.max_text_seq_length
        ours, theirs = model.backbone.patch_embed.pos_embedding, backbone.patch_embed.pos_embedding
        assert ours.shape[1] == theirs.shape[1] - text + horizon
        torch.testing.assert_close(ours[:, :horizon], theirs[:, :horizon], rtol=0, atol=0)
        torch.testing.assert_close(ours[:, horizon:], theirs[:, text:], rtol=0, atol=0)
        with torch.no_grad():
            video_positions = model.backbone.patch_embed.pos_embedding[:, model.config.horizon :]
            video_positions.add_(1e-2 * torch.randn_like(video_positions))  # not a constant: layer norm removes that
        assert init_difference(backbone, model) > 1e-5
        frames = (backbone.config.sample_frames - 1) // backbone.config.temporal_compression_ratio + 1
        noisy = torch.zeros(1, frames - 1, 16, 8, 12)
        with pytest.raises(ValueError, match="learned positional embeddings"):
            model(noisy, noisy, torch.zeros(1, 8, 2), torch.tensor([1]), noisy, noisy)


def test_check_init_command(tmp_path, capsys):
    backbone = _random_cogvideox(True)
    backbone.save_pretrained(tmp_path / "CogVideoX-tiny" / "transformer")
    assert main(["check-init", "--init-from", str(tmp_path / "CogVideoX-tiny")]) == 0
    assert "largest |SWAM RGB - CogVideoX| = " in capsys.readouterr().err
    assert main(["check-init", "--preset", "micro"]) == 0
    assert main(["check-init", "--init-from", str(tmp_path / "none")]) == 2
    assert "no CogVideoX transformer at" in capsys.readouterr().err


def test_outputs_shapes_and_new_heads_start_at_zero():
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro"))
    frames, channels = 8, 4
    noisy = torch.randn(2, frames, channels, 8, 8)
    condition = model.conditions(torch.randn(2, channels, 8, 8), torch.randn(2, channels, 8, 8), frames)
    assert torch.equal(condition[:, 1:-1], torch.zeros_like(condition[:, 1:-1]))
    out = model(noisy, condition, torch.randn(2, 8, 2), torch.tensor([3, 900]), torch.randn_like(noisy), condition)
    assert out.rgb.shape == out.depth.shape == noisy.shape and out.actions.shape == (2, 8, 2)
    assert out.visual_tokens.shape == (2, frames * 16, 32) and out.action_tokens.shape == (2, 8, 32)
    assert torch.count_nonzero(out.depth) == 0 and torch.count_nonzero(out.actions) == 0
    assert model.refine_actions(out.action_tokens, out.visual_tokens).shape == (2, 8, 2)


def test_gradients_reach_every_new_module_after_one_step():
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro"))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    noisy = torch.randn(2, 8, 4, 8, 8)
    condition = model.conditions(torch.randn(2, 4, 8, 8), torch.randn(2, 4, 8, 8), 8)
    for _ in range(2):
        out = model(noisy, condition, torch.randn(2, 8, 2), torch.tensor([3, 900]), torch.randn_like(noisy), condition)
        loss = (
            out.rgb.square().mean()
            + (out.depth - 1).square().mean()
            + (out.actions - 1).square().mean()
            + (model.refine_actions(out.action_tokens, out.visual_tokens) - 1).square().mean()
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    for name in (
        "depth_proj_out.weight",
        "action_proj_out.weight",
        "action_embedding.2.weight",
        "vgar.projection.weight",
        "condition_encoder.head.6.weight",
    ):
        assert torch.count_nonzero(dict(model.named_parameters())[name]) > 0, name


def test_condition_encoder_starts_silent_and_then_carries_start_and_goal_to_the_actions():
    shape = SWAMTransformer.load_config_from_preset("micro")
    torch.manual_seed(0)
    with_encoder = SWAMTransformer(**shape)
    torch.manual_seed(0)
    without = SWAMTransformer(**{**shape, "condition_width": 0})
    without.load_state_dict({k: v for k, v in with_encoder.state_dict().items() if not k.startswith("condition_")})
    noisy, actions = torch.randn(2, 8, 4, 8, 8), torch.randn(2, 8, 2)
    start, goal = torch.randn(2, 4, 8, 8), torch.randn(2, 4, 8, 8)
    condition, t = with_encoder.conditions(start, goal, 8), torch.tensor([3, 900])
    run = lambda model, cond: model(noisy, cond, actions, t, noisy, cond)  # noqa: E731
    torch.testing.assert_close(
        run(with_encoder, condition).action_tokens, run(without, condition).action_tokens
    )  # zero-initialised output
    torch.nn.init.normal_(with_encoder.condition_encoder.head[-1].weight, std=0.1)
    swapped = with_encoder.conditions(goal, start, 8)
    # Only the end slots of the condition feed the encoder: swapping start and goal moves the action tokens directly.
    assert (run(with_encoder, condition).condition - run(with_encoder, swapped).condition).abs().max() > 1e-3


def test_save_and_load_round_trip(tmp_path):
    model = SWAMTransformer(**{**SWAMTransformer.load_config_from_preset("micro"), "use_vgar": False})
    with torch.no_grad():
        model.action_proj_out.weight.normal_()
    model.save_pretrained(tmp_path / "ckpt")
    loaded = SWAMTransformer.from_pretrained(tmp_path / "ckpt")
    assert loaded.vgar is None and loaded.config.use_depth
    torch.testing.assert_close(loaded.action_proj_out.weight, model.action_proj_out.weight)


def test_vgar_is_the_papers_gated_residual():
    vgar = VGAR(dim=16, num_heads=2)
    actions, visual = torch.randn(3, 8, 16), torch.randn(3, 20, 16)
    torch.testing.assert_close(vgar.refine(actions, visual), actions)  # W(C) = 0 at the start
    with torch.no_grad():
        vgar.projection.weight.normal_()
    query, context = vgar.norm_actions(actions), vgar.norm_visual(visual)
    attended, _ = vgar.cross_attention(query, context, context)
    gate = torch.sigmoid(vgar.gate(torch.cat([query, attended], -1)))
    torch.testing.assert_close(vgar.refine(actions, visual), actions + gate * vgar.projection(attended))


def test_rope_interpolation_keeps_longer_sequences_in_the_trained_range():
    model = SWAMTransformer(**{**SWAMTransformer.load_config_from_preset("micro"), "rope_base_frames": 8})
    short_cos, _ = model.rotary_embedding(8, 8, 8)
    long_cos, _ = model.rotary_embedding(64, 8, 8)
    assert long_cos.shape[0] == 64 * 16
    plain = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro"))
    torch.testing.assert_close(plain.rotary_embedding(8, 8, 8)[0], short_cos)
    assert not torch.allclose(plain.rotary_embedding(64, 8, 8)[0], long_cos)


def test_noise_scale_zero_makes_deterministic_samplers_ignore_the_seed():
    from diffusers import DDPMScheduler

    from swam_pipeline.sampling import denoise, make_sampler, query_seed

    torch.manual_seed(0)
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro")).eval()
    scheduler = make_sampler("ddim", DDPMScheduler(num_train_timesteps=1000, prediction_type="v_prediction"), 3)
    start, goal = torch.randn(1, 4, 8, 8), torch.randn(1, 4, 8, 8)
    sample = lambda seed, scale: denoise(
        model, scheduler, start, goal, start, goal, 8, 8, torch.Generator().manual_seed(seed), noise_scale=scale
    )  # noqa: E731
    torch.testing.assert_close(sample(1, 0.0).rgb, sample(2, 0.0).rgb)
    assert not torch.allclose(sample(1, 1.0).rgb, sample(2, 1.0).rgb)
    assert query_seed(0, "a") != query_seed(0, "b") and query_seed(0, "a") == query_seed(0, "a") != query_seed(1, "a")


def test_the_rotary_grid_crop_is_diffusers_own():
    from diffusers.pipelines.cogvideo.pipeline_cogvideox import get_resize_crop_region_for_grid as reference

    from swam_pipeline.model.transformer import get_resize_crop_region_for_grid

    for src in [(4, 4), (8, 8), (30, 45), (60, 90), (7, 13), (13, 7), (1, 50)]:
        for target in [(4, 4), (45, 30), (90, 60), (8, 16)]:
            assert get_resize_crop_region_for_grid(src, *target) == reference(src, *target)


def test_blend_prior_makes_the_goal_slot_the_given_goal_and_sampling_adds_it_back():
    from diffusers import DDPMScheduler

    from swam_pipeline.model.training import noise_batch
    from swam_pipeline.sampling import denoise, make_sampler

    torch.manual_seed(0)
    model = SWAMTransformer(**{**SWAMTransformer.load_config_from_preset("micro"), "frame_prior": "blend"}).eval()
    start, goal = torch.randn(2, 4, 8, 8), torch.randn(2, 4, 8, 8)
    prior = model.frame_prior(start, goal, 8)
    torch.testing.assert_close(prior[:, -1], goal)
    torch.testing.assert_close(prior[:, 3], 0.5 * start + 0.5 * goal)
    torch.testing.assert_close(model.frame_prior(start, None, 8)[:, 5], start)  # a world model knows no goal
    scheduler = DDPMScheduler(num_train_timesteps=1000, prediction_type="v_prediction")
    target = torch.randn(2, 8, 4, 8, 8)
    target[:, -1] = goal
    batch = {
        "target_rgb": target,
        "target_depth": target,
        "start_rgb": start,
        "goal_rgb": goal,
        "start_depth": start,
        "goal_depth": goal,
        "actions": torch.zeros(2, 8, 2),
    }
    noised = noise_batch(
        model, scheduler, batch, torch.tensor([10, 900]), torch.Generator().manual_seed(0), use_depth=True
    )
    assert noised.clean["rgb"][:, -1].abs().max() < 1e-6  # the goal slot's residual: nothing to learn
    torch.testing.assert_close(noised.latents("rgb", noised.clean["rgb"]), target)
    sampler = make_sampler("ddim", scheduler, 3)
    plain = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro")).eval()
    plain.load_state_dict(model.state_dict())
    with_prior = denoise(model, sampler, start, goal, start, goal, 8, 8, torch.Generator().manual_seed(1))
    without = denoise(plain, sampler, start, goal, start, goal, 8, 8, torch.Generator().manual_seed(1))
    torch.testing.assert_close(
        with_prior.rgb, without.rgb + prior
    )  # same weights, same draws: the samples differ by the prior only
    torch.testing.assert_close(with_prior.depth, without.depth + prior)


def test_pair_condition_puts_start_and_goal_in_every_slot_and_condition_to_frames_starts_silent():
    torch.manual_seed(0)
    condition = SWAMTransformer.conditions(torch.randn(1, 4, 8, 8), torch.randn(1, 4, 8, 8), 8)
    paired = SWAMTransformer.pair(condition)
    assert paired.shape == (1, 8, 8, 8, 8)
    torch.testing.assert_close(paired[:, 4, :4], condition[:, 0])
    torch.testing.assert_close(paired[:, 2, 4:], condition[:, -1])
    config = SWAMTransformer.load_config_from_preset("micro")
    model = SWAMTransformer(**{**config, "pair_condition": True, "condition_to_frames": True})
    assert model.backbone.patch_embed.proj.in_channels == 2 * 4 * 4
    torch.testing.assert_close(
        model.condition_frames_proj.weight, torch.zeros_like(model.condition_frames_proj.weight)
    )
    out = model(
        torch.randn(1, 8, 4, 8, 8),
        condition,
        torch.randn(1, 8, 2),
        torch.tensor([500]),
        torch.randn(1, 8, 4, 8, 8),
        condition,
    )
    assert out.rgb.shape == (1, 8, 4, 8, 8) and torch.isfinite(out.rgb).all()


@pytest.mark.parametrize("mode", ["patches", "encoder"])
def test_condition_tokens_reach_the_actions_through_attention(mode):
    torch.manual_seed(0)
    config = {**SWAMTransformer.load_config_from_preset("micro"), "condition_tokens": mode, "use_vgar": False}
    model = SWAMTransformer(**config).eval()
    assert model.condition_positions.shape == (1, 16 if mode == "patches" else 4, 32)
    for layer in (model.action_proj_out, model.condition_token_proj, model.condition_encoder.head[-1]):
        assert not layer.weight.any()  # new modules start silent
        torch.nn.init.normal_(layer.weight, std=0.2)
    condition = SWAMTransformer.conditions(torch.randn(1, 4, 8, 8), torch.randn(1, 4, 8, 8), 8)
    inputs = (torch.randn(1, 8, 4, 8, 8), condition, torch.randn(1, 8, 2), torch.tensor([999]))
    with torch.no_grad():
        out = model(*inputs, inputs[0], condition)
        head = model.condition_encoder.head[-1]
        head.weight.mul_(2.0)
        doubled = model(*inputs, inputs[0], condition)
        model.condition_token_proj.weight.zero_()
        silent = model(*inputs, inputs[0], condition)
    assert out.action_tokens.shape == (1, 8, 32)  # the condition tokens do not leave the backbone
    assert not torch.allclose(out.actions, silent.actions, atol=1e-4)  # the tokens are read
    if mode == "encoder":  # its pooled vector is computed for the encoder's own loss, never added to the actions
        torch.testing.assert_close(out.actions, doubled.actions)
        assert not torch.allclose(out.condition, doubled.condition)
    else:
        assert not torch.allclose(out.actions, doubled.actions, atol=1e-4)  # the vector is added as before


def test_actions_noised_apart_from_the_frames_carry_their_own_timestep():
    config = dataclasses.replace(TRAIN_PRESETS["micro"], action_timestep_sampling="high")
    draws = draw_action_timesteps(config, 1000, 4000, torch.Generator().manual_seed(0))
    assert 0.6 < (draws >= 700).float().mean() < 0.7 and draws.min() < 700  # half high, half uniform
    assert draw_action_timesteps(TRAIN_PRESETS["micro"], 1000, 4, torch.Generator()) is None
    torch.manual_seed(0)
    model = SWAMTransformer(
        **{**SWAMTransformer.load_config_from_preset("micro"), **config.model_kwargs(), "use_vgar": False}
    ).eval()
    assert model.action_time_embed is not None and not model.action_time_embed[-1].weight.any()
    torch.nn.init.normal_(model.action_time_embed[-1].weight, std=0.2)
    torch.nn.init.normal_(model.action_proj_out.weight, std=0.2)
    condition = SWAMTransformer.conditions(torch.randn(1, 4, 8, 8), torch.randn(1, 4, 8, 8), 8)
    frames, actions = torch.randn(1, 8, 4, 8, 8), torch.randn(1, 8, 2)
    with torch.no_grad():
        shared = model(frames, condition, actions, torch.tensor([500]), frames, condition)
        same = model(
            frames, condition, actions, torch.tensor([500]), frames, condition, action_timestep=torch.tensor([500])
        )
        apart = model(
            frames, condition, actions, torch.tensor([500]), frames, condition, action_timestep=torch.tensor([950])
        )
    torch.testing.assert_close(shared.actions, same.actions)  # sampling: one timestep for both
    assert not torch.allclose(shared.actions, apart.actions, atol=1e-4)
    with pytest.raises(InputError, match="action timestep sampling"):
        dataclasses.replace(config, action_timestep_sampling="late")
