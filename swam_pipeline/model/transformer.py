"""The SWAM joint world-action transformer, built on diffusers' CogVideoX blocks.

One token sequence holds both modalities (the paper's Sec. 3.2):

- visual tokens: the patch embedding of, channel-concatenated per latent frame,
  [noisy RGB | RGB condition | noisy depth | depth condition], where a condition tensor holds the
  start latent in the first frame slot and the goal latent in the last, zeros elsewhere (the
  CogVideoX-I2V way of conditioning, extended to the goal and to depth). The first 2C channels
  are exactly CogVideoX-I2V's [noisy | image] layout, so its weights transfer as they are.
- action tokens: each noisy normalised 2D action (with a sinusoidal code of its step) embedded by
  an MLP and passed through the patch embedding's text projection, in the second token stream
  CogVideoX uses for text, so the blocks are used unchanged (each stream keeps its own
  adaptive-norm "expert" parameters).

The conditions also reach the action tokens directly: a small siamese convolutional encoder of the
start and goal latents (RGB and depth of each, compared as [s, g, g - s, s * g], as GNM compares its
two images) adds one vector to every action token (one for all, so any horizon works). The paper
leaves open how its action tokens read the conditions; measured on the tiny world, a from-scratch
4-layer transformer never learned to (start/goal swapped: actions moved by < 1 %; the posterior mean
at t = T stayed the mean path), while this encoder alone, trained as a regressor on the same
latents, beats the pixel GNM. With `condition_tokens="encoder"` the encoder's feature map before pooling enters the
action stream as clean tokens instead, and the action tokens read it through attention (docs/model.md).

The frames may be diffused relative to a prior (`frame_prior="blend"`; the `swam_blend_prior` ablation): the
target of frame k of F is its latent minus the blend (1 - k/F) start + (k/F) goal, so the goal slot's
target is zero and the model starts from the trivial interpolation instead of having to learn to copy
its condition (measured: within the tiny budget it did not; docs/results.md). Sampling adds the prior
back.

Outputs: the diffusion target (epsilon or v, as the scheduler was trained) for the RGB latents
(CogVideoX's own output head), for the depth latents (a new head) and for the actions (a new head
on the final action tokens), plus the final-layer visual
tokens X_v and action tokens X_a for VGAR. Every module CogVideoX does not have starts at zero, so
a model built from pretrained CogVideoX weights first behaves as that generator.
"""

from __future__ import annotations

import inspect
import math
import dataclasses
from dataclasses import dataclass

import torch
from diffusers import CogVideoXTransformer3DModel
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.embeddings import get_3d_rotary_pos_embed
from diffusers.models.modeling_utils import ModelMixin
from torch import nn

from swam_pipeline.datasets.actions import standardize_actions, unstandardize_actions
from swam_pipeline.model.vgar import VGAR

# CogVideoXTransformer3DModel arguments a SWAM config carries over unchanged.
BACKBONE_KEYS = (
    "num_attention_heads",
    "attention_head_dim",
    "time_embed_dim",
    "text_embed_dim",
    "num_layers",
    "dropout",
    "attention_bias",
    "sample_width",
    "sample_height",
    "sample_frames",
    "patch_size",
    "temporal_compression_ratio",
    "activation_fn",
    "timestep_activation_fn",
    "norm_elementwise_affine",
    "norm_eps",
    "spatial_interpolation_scale",
    "temporal_interpolation_scale",
    "use_rotary_positional_embeddings",
    "flip_sin_to_cos",
    "freq_shift",
    "patch_bias",
    "use_learned_positional_embeddings",
)
STEP_CODE_DIM = 16
FRAME_PRIORS = ("none", "blend")
# How the start and goal latents enter the action stream as clean tokens (SWAMTransformer.condition_tokens).
CONDITION_TOKENS = ("none", "patches", "encoder")


def get_resize_crop_region_for_grid(
    src: tuple[int, int], tgt_width: int, tgt_height: int
) -> tuple[tuple[int, int], tuple[int, int]]:
    """The crop of CogVideoX's rotary grid for a latent grid `src` (height, width): ((top, left), (bottom, right)).

    Copied from diffusers 0.43.0, diffusers/pipelines/cogvideo/pipeline_cogvideox.py (Apache-2.0), so that the model
    imports only diffusers' model modules: the pipeline module imports Hugging Face transformers at its top.
    tests/test_model.py checks it against diffusers' own.
    """
    height, width = src
    if height / width > tgt_height / tgt_width:
        resize_height, resize_width = tgt_height, int(round(tgt_height / height * width))
    else:
        resize_width, resize_height = tgt_width, int(round(tgt_width / width * height))
    crop_top = int(round((tgt_height - resize_height) / 2.0))
    crop_left = int(round((tgt_width - resize_width) / 2.0))
    return (crop_top, crop_left), (crop_top + resize_height, crop_left + resize_width)


@dataclass
class SWAMOutput:
    rgb: torch.Tensor  # the diffusion target (epsilon or v) for the RGB latents [B, F, C, h, w]
    depth: torch.Tensor | None  # ... for the depth latents [B, F, C, h, w]
    actions: torch.Tensor  # ... for the standardised actions [B, N, 2]
    visual_tokens: torch.Tensor  # X_v [B, L, D]
    action_tokens: torch.Tensor  # X_a [B, N, D]
    condition: torch.Tensor | None = None  # the ConditionEncoder's vector [B, 1, D]

    def float(self) -> SWAMOutput:
        """Every tensor in float32 (what came out of bf16 autocast, for float32 schedulers and modules)."""
        values = (getattr(self, field.name) for field in dataclasses.fields(self))  # astuple would deep-copy them
        return SWAMOutput(*(None if value is None else value.float() for value in values))


def step_code(num_steps: int, device=None) -> torch.Tensor:
    """Sinusoidal code [N, STEP_CODE_DIM] of each action's step, so action tokens know their order."""
    steps = torch.arange(num_steps, device=device, dtype=torch.float32)[:, None]
    frequencies = torch.exp(-math.log(100.0) * torch.arange(STEP_CODE_DIM // 2, device=device) / (STEP_CODE_DIM // 2))
    return torch.cat([torch.sin(steps * frequencies), torch.cos(steps * frequencies)], dim=-1)


class ConditionEncoder(nn.Module):
    """Start and goal latents [B, S, h, w] (S: RGB and depth channels of one frame) -> a vector for the action
    tokens [B, 1, D]."""

    def __init__(self, in_channels: int, width: int, out_dim: int, hidden: int = 256):
        super().__init__()
        block = lambda cin, cout, stride: nn.Sequential(
            nn.Conv2d(cin, cout, 3, stride, 1), nn.GroupNorm(8, cout), nn.SiLU()
        )  # noqa: E731
        self.encoder = nn.Sequential(block(in_channels, width, 1), block(width, width, 2), block(width, width, 1))
        self.head = nn.Sequential(
            block(4 * width, width, 1),
            block(width, width, 2),
            nn.AdaptiveAvgPool2d(4),
            nn.Flatten(),
            nn.Linear(16 * width, hidden),
            nn.SiLU(),
            nn.Linear(hidden, out_dim),
        )

    def feature_map(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The compared start and goal features before pooling [B, width, h/4, w/4]."""
        features = self.encoder(torch.cat([start, goal]))
        s, g = features.chunk(2)
        return self.head[:2](torch.cat([s, g, g - s, s * g], dim=1))

    def forward(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.head[2:](self.feature_map(start, goal))[:, None]


def learned_position_frames(config) -> int | None:
    """The latent frames a CogVideoX config's learned positions (5b-I2V) exist for; None without them (any count)."""
    if not config.get("use_learned_positional_embeddings"):
        return None
    return (config["sample_frames"] - 1) // config.get("temporal_compression_ratio", 4) + 1


def blend_latents(start: torch.Tensor, goal: torch.Tensor, num_frames: int) -> torch.Tensor:
    """[B, C, h, w] start and goal latents -> [B, F, C, h, w]: frame k of F is (1 - k/F) start + (k/F) goal."""
    weights = (
        torch.arange(1, num_frames + 1, device=start.device, dtype=start.dtype).div_(num_frames).view(1, -1, 1, 1, 1)
    )
    return (1 - weights) * start[:, None] + weights * goal[:, None]


class SWAMTransformer(ModelMixin, ConfigMixin):
    r"""
    The joint world-action denoiser: CogVideoX's transformer over the frame latents (RGB and depth) and the
    action tokens.

    Parameters:
        latent_channels (`int`, defaults to 16): channels of the VAE's latents (each of RGB and depth).
        num_attention_heads, attention_head_dim, time_embed_dim, text_embed_dim, num_layers, dropout, attention_bias,
        sample_width, sample_height, sample_frames, patch_size, temporal_compression_ratio, activation_fn,
        timestep_activation_fn, norm_elementwise_affine, norm_eps, spatial_interpolation_scale,
        temporal_interpolation_scale,
        use_rotary_positional_embeddings, flip_sin_to_cos, freq_shift, patch_bias, use_learned_positional_embeddings:
            passed unchanged to `CogVideoXTransformer3DModel` (see its documentation); `text_embed_dim` is the width of
            the action tokens before the patch embedding's projection. Learned positions (CogVideoX-5b-I2V) cover
            exactly the sample's latent frames and size.
        horizon (`int`, defaults to 8): actions per plan (the action tokens). action_dim (`int`, defaults to 2):
        numbers per action (planar x, y deltas). use_depth (`bool`, defaults to `True`): diffuse depth latents beside
        RGB and take depth conditions. use_vgar (`bool`, defaults to `True`): build the VGAR module that refines the
        actions from the final-layer tokens. rope_base_frames (`int`, defaults to 0): temporal rotary positions of
        longer sequences are interpolated into this
            many latent frames (variable-length training); 0 never interpolates.
        action_mean, action_std (`tuple[float, ...]`): per-dimension statistics of the NWM-normalised training actions;
            the model diffuses the actions standardised by them.
        condition_width (`int`, defaults to 0): width of the `ConditionEncoder` that adds a start-and-goal vector to
            every action token; 0 builds none.
        condition_to_frames (`bool`, defaults to `False`): that vector also joins the timestep embedding, so it
            modulates the frame tokens too.
        frame_prior (`str`, defaults to `"none"`): what the frames are diffused relative to: `"none"` (the latents) or
            `"blend"` (their residual from the linear blend of start and goal latents; see `frame_prior()`).
        pair_condition (`bool`, defaults to `False`): every frame slot also carries the start and goal latents.
        condition_tokens (`str`, defaults to `"none"`): the start and goal also enter the action stream as clean
            tokens with learned positions, which the action tokens attend to (the paper's "one unified token sequence
            that contains conditions"): `"patches"`, one token per patch position holding that patch of both latents
            (RGB and depth); `"encoder"`, one per position of the `ConditionEncoder`'s compared feature map before
            pooling, whose pooled vector then is not added to the action tokens (the transformer reads the map; the
            vector is still returned for the encoder's own regression loss, `TrainConfig.condition_loss_weight`).
        action_time_embedding (`bool`, defaults to `False`): the action tokens also get an embedding of their own
            noise level (`forward(action_timestep=...)`), so that training can noise the actions apart from the
            frames (`TrainConfig.action_timestep_sampling`).
    """

    _supports_gradient_checkpointing = True
    # The dtype of the frozen pretrained weights (swam_pipeline.model.lora.add_lora); every weight of a model built or
    # loaded here is float32.
    frozen_dtype = torch.float32

    @register_to_config
    def __init__(
        self,
        latent_channels: int = 16,
        num_attention_heads: int = 4,
        attention_head_dim: int = 32,
        time_embed_dim: int = 128,
        text_embed_dim: int = 128,
        num_layers: int = 4,
        dropout: float = 0.0,
        attention_bias: bool = True,
        sample_width: int = 8,
        sample_height: int = 8,
        sample_frames: int = 8,
        patch_size: int = 2,
        temporal_compression_ratio: int = 1,
        activation_fn: str = "gelu-approximate",
        timestep_activation_fn: str = "silu",
        norm_elementwise_affine: bool = True,
        norm_eps: float = 1e-5,
        spatial_interpolation_scale: float = 1.875,
        temporal_interpolation_scale: float = 1.0,
        use_rotary_positional_embeddings: bool = True,
        flip_sin_to_cos: bool = True,
        freq_shift: int = 0,
        patch_bias: bool = True,
        use_learned_positional_embeddings: bool = False,
        horizon: int = 8,
        action_dim: int = 2,
        use_depth: bool = True,
        use_vgar: bool = True,
        # Temporal positions of a sequence longer than this are interpolated into it (RoPE
        # position interpolation, the supplement's variable-length training); 0: never.
        rope_base_frames: int = 0,
        # The steps of the longest segments a variable-length model was trained on (0: not recorded); positions are
        # interpolated, so a longer plan would run, but on segment lengths the model never saw.
        longest_horizon: int = 0,
        # Per-dimension mean and std of the normalised training actions. NWM's normalisation leaves
        # the 8 deltas with a std near 0.06, so with unit noise the diffusion loss barely rewards
        # reading the start and goal; the model diffuses standardised actions instead.
        action_mean: tuple[float, ...] = (0.0, 0.0),
        action_std: tuple[float, ...] = (1.0, 1.0),
        # Width of the ConditionEncoder that feeds the start and goal latents to the action tokens; 0: none.
        condition_width: int = 0,
        # The ConditionEncoder's vector also joins the timestep embedding that modulates every block (both streams), so
        # the frames' loss trains the encoder too: predicting the frames between start and goal needs the motion
        # between them.
        condition_to_frames: bool = False,
        # What the frames are diffused relative to: "none" (the latents themselves, the paper's) or "blend" (the
        # residual from the linear blend of the start and goal latents, or from the start latent where no goal is
        # given).
        frame_prior: str = "none",
        # Every frame slot also carries the start and goal latents side by side (extra input channels), so each visual
        # token holds start and goal at its own place, as GNM stacks its two images, for the frame and action tokens to
        # compare.
        pair_condition: bool = False,
        condition_tokens: str = "none",
        action_time_embedding: bool = False,
    ):
        super().__init__()
        if frame_prior not in FRAME_PRIORS:
            raise ValueError(f"frame_prior {frame_prior!r}: expected one of {', '.join(FRAME_PRIORS)}")
        if condition_tokens not in CONDITION_TOKENS:
            raise ValueError(f"condition_tokens {condition_tokens!r}: expected one of {', '.join(CONDITION_TOKENS)}")
        if condition_tokens == "encoder" and not condition_width:
            raise ValueError("condition_tokens 'encoder' needs a ConditionEncoder (condition_width > 0)")
        streams = (4 if use_depth else 2) * (2 if pair_condition else 1)
        self.backbone = CogVideoXTransformer3DModel(
            in_channels=streams * latent_channels,
            out_channels=latent_channels,
            max_text_seq_length=horizon,
            **{key: value for key, value in self.config.items() if key in BACKBONE_KEYS},
        )
        inner = num_attention_heads * attention_head_dim
        output_dim = patch_size * patch_size * latent_channels
        self.depth_proj_out = nn.Linear(inner, output_dim) if use_depth else None
        self.action_embedding = nn.Sequential(
            nn.Linear(action_dim + STEP_CODE_DIM, inner), nn.SiLU(), nn.Linear(inner, text_embed_dim)
        )
        self.action_norm = nn.LayerNorm(inner, eps=norm_eps)
        self.action_proj_out = nn.Linear(inner, action_dim)
        self.vgar = VGAR(inner, num_attention_heads, action_dim, norm_eps) if use_vgar else None
        self.condition_encoder = self.condition_head = None
        if condition_width:
            self.condition_encoder = ConditionEncoder(
                latent_channels * (2 if use_depth else 1), condition_width, text_embed_dim
            )
            # Training only: regresses the clean standardised actions from the encoder's vector
            # (TrainConfig.condition_loss_weight).
            self.condition_head = nn.Linear(text_embed_dim, horizon * action_dim)
        self.condition_frames_proj = (
            nn.Linear(text_embed_dim, time_embed_dim) if condition_width and condition_to_frames else None
        )
        self.condition_token_proj = self.condition_positions = None
        if condition_tokens != "none":
            ends = 2 * latent_channels * (2 if use_depth else 1)
            reduction = patch_size if condition_tokens == "patches" else 4
            features = ends * patch_size * patch_size if condition_tokens == "patches" else condition_width
            self.condition_token_proj = nn.Linear(features, inner)
            grid = (sample_height // reduction) * (sample_width // reduction)
            self.condition_positions = nn.Parameter(torch.randn(1, grid, inner) * 0.02)
        self.action_time_embed = (
            nn.Sequential(nn.Linear(inner, inner), nn.SiLU(), nn.Linear(inner, text_embed_dim))
            if action_time_embedding
            else None
        )
        self.gradient_checkpointing = False
        self.zero_new_outputs()

    @classmethod
    def load_config_from_preset(cls, preset: str) -> dict:
        """The full configuration (defaults filled in) of a preset in SWAM_PRESETS."""
        from swam_pipeline.model.presets import SWAM_PRESETS

        defaults = {
            name: parameter.default
            for name, parameter in inspect.signature(cls.__init__).parameters.items()
            if name != "self"
        }
        return {**defaults, **SWAM_PRESETS[preset]}

    def zero_new_outputs(self) -> None:
        """Zero the layers through which the new inputs and outputs enter, as the paper initialises them."""
        encoder_out = self.condition_encoder.head[-1] if self.condition_encoder is not None else None
        for layer in (
            self.depth_proj_out,
            self.action_embedding[-1],
            self.action_proj_out,
            encoder_out,
            self.condition_frames_proj,
            self.condition_token_proj,
            None if self.action_time_embed is None else self.action_time_embed[-1],
        ):
            if layer is not None:
                nn.init.zeros_(layer.weight)
                nn.init.zeros_(layer.bias)

    def standardize_actions(self, actions: torch.Tensor) -> torch.Tensor:
        return standardize_actions(actions, self.config.action_mean, self.config.action_std)

    def unstandardize_actions(self, standardized: torch.Tensor) -> torch.Tensor:
        """Standardised actions (what the model diffuses and VGAR outputs) -> NWM-normalised ones."""
        return unstandardize_actions(standardized, self.config.action_mean, self.config.action_std)

    @property
    def inner_dim(self) -> int:
        return self.config.num_attention_heads * self.config.attention_head_dim

    def rotary_embedding(self, num_frames: int, height: int, width: int, device=None):
        """CogVideoX's 3D rotary embedding for a latent grid, exactly as its pipeline computes it."""
        if not self.config.use_rotary_positional_embeddings:
            return None
        p = self.config.patch_size
        grid_h, grid_w = height // p, width // p
        crops = get_resize_crop_region_for_grid(
            (grid_h, grid_w), self.config.sample_width // p, self.config.sample_height // p
        )
        base = self.config.rope_base_frames
        if base and num_frames > base:
            cos, sin = get_3d_rotary_pos_embed(
                self.config.attention_head_dim, crops, (grid_h, grid_w), num_frames, device=device
            )
            return self._interpolate_time(cos, sin, num_frames, grid_h * grid_w, base, crops, (grid_h, grid_w), device)
        return get_3d_rotary_pos_embed(
            self.config.attention_head_dim, crops, (grid_h, grid_w), num_frames, device=device
        )

    def _interpolate_time(self, cos, sin, num_frames, tokens_per_frame, base, crops, grid, device):
        """Replace the temporal part of the rotary code by positions squeezed into [0, base)."""
        from diffusers.models.embeddings import get_1d_rotary_pos_embed

        dim_t = self.config.attention_head_dim // 4
        positions = torch.arange(num_frames, device=device, dtype=torch.float32) * (base / num_frames)
        t_cos, t_sin = get_1d_rotary_pos_embed(dim_t, positions, use_real=True)
        cos = cos.view(num_frames, tokens_per_frame, -1).clone()
        sin = sin.view(num_frames, tokens_per_frame, -1).clone()
        cos[..., : t_cos.shape[-1]] = t_cos[:, None]
        sin[..., : t_sin.shape[-1]] = t_sin[:, None]
        return cos.flatten(0, 1), sin.flatten(0, 1)

    @staticmethod
    def conditions(start: torch.Tensor, goal: torch.Tensor, num_frames: int) -> torch.Tensor:
        """[B, C, h, w] start and goal latents -> [B, F, C, h, w]: start in slot 0, goal in the last slot."""
        condition = start.new_zeros(start.shape[0], num_frames, *start.shape[1:])
        condition[:, 0] = start
        condition[:, -1] = goal
        return condition

    @staticmethod
    def pair(condition: torch.Tensor) -> torch.Tensor:
        """[B, F, C, h, w] condition (start in slot 0, goal in the last) -> [B, F, 2C, h, w]: start and goal in
        every slot."""
        frames = condition.shape[1]
        return torch.cat([condition[:, :1], condition[:, -1:]], dim=2).expand(-1, frames, -1, -1, -1)

    def frame_prior(self, start: torch.Tensor, goal: torch.Tensor | None, num_frames: int) -> torch.Tensor | None:
        """The latents [B, F, C, h, w] the frames after the start are diffused relative to (None: the latents
        themselves): frame k of F is (1 - k/F) start + (k/F) goal, so the goal slot is the goal; with no goal, the
        start repeated."""
        if self.config.frame_prior == "none":
            return None
        if goal is None:
            return start[:, None].expand(-1, num_frames, *start.shape[1:])
        return blend_latents(start, goal, num_frames)

    def encode_conditions(
        self,
        start_rgb: torch.Tensor,
        goal_rgb: torch.Tensor,
        start_depth: torch.Tensor | None = None,
        goal_depth: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The ConditionEncoder's vector [B, 1, D] for start and goal latents [B, C, h, w] (depth ones when the
        model has depth)."""
        if self.config.use_depth:
            start_rgb, goal_rgb = torch.cat([start_rgb, start_depth], dim=1), torch.cat([goal_rgb, goal_depth], dim=1)
        return self.condition_encoder(start_rgb, goal_rgb)

    def condition_patches(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Start and goal latents [B, S, h, w] -> [B, 2S p p, h/p, w/p]: each patch of both, as one feature vector."""
        p = self.config.patch_size
        ends = torch.cat([start, goal], dim=1)
        batch, channels, height, width = ends.shape
        patches = ends.reshape(batch, channels, height // p, p, width // p, p).permute(0, 1, 3, 5, 2, 4)
        return patches.reshape(batch, channels * p * p, height // p, width // p)

    def condition_sequence(self, features: torch.Tensor) -> torch.Tensor:
        """A feature map of the conditions [B, E, H, W] -> clean condition tokens [B, H W, D] with learned
        positions."""
        tokens = self.condition_token_proj(features.flatten(2).transpose(1, 2))
        if tokens.shape[1] != self.condition_positions.shape[1]:
            raise ValueError(
                f"condition tokens have learned positions for {self.condition_positions.shape[1]} positions (the "
                f"{self.config.sample_height}x{self.config.sample_width} latents); got {tokens.shape[1]}"
            )
        return tokens + self.condition_positions.to(tokens.dtype)

    def embed_actions(self, noisy_actions: torch.Tensor) -> torch.Tensor:
        code = step_code(noisy_actions.shape[1], noisy_actions.device).to(noisy_actions.dtype)
        return self.action_embedding(torch.cat([noisy_actions, code.expand(noisy_actions.shape[0], -1, -1)], dim=-1))

    def forward(
        self,
        noisy_rgb: torch.Tensor,
        rgb_condition: torch.Tensor,
        noisy_actions: torch.Tensor,
        timestep: torch.Tensor,
        noisy_depth: torch.Tensor | None = None,
        depth_condition: torch.Tensor | None = None,
        image_rotary_emb=None,
        action_timestep: torch.Tensor | None = None,
    ) -> SWAMOutput:
        if self.frozen_dtype == torch.bfloat16 and not torch.is_autocast_enabled(noisy_rgb.device.type):
            # Frozen bf16 weights (LoRA with frozen_dtype bfloat16) take fp32 inputs only under bf16 autocast: without
            # it their first projection fails on mismatched dtypes (a preview or a plan outside the training step);
            # what comes out is float32, as for the caller's fp32 modules (VGAR, the losses).
            with torch.autocast(noisy_rgb.device.type, torch.bfloat16):
                return self.forward(
                    noisy_rgb,
                    rgb_condition,
                    noisy_actions,
                    timestep,
                    noisy_depth,
                    depth_condition,
                    image_rotary_emb,
                    action_timestep,
                ).float()
        backbone = self.backbone
        batch, frames, _, height, width = noisy_rgb.shape
        parts = [noisy_rgb, rgb_condition]
        if self.config.use_depth:
            if noisy_depth is None or depth_condition is None:
                raise ValueError("this model was built with depth: pass noisy_depth and depth_condition")
            parts += [noisy_depth, depth_condition]
        if self.config.pair_condition:
            parts += [self.pair(rgb_condition)] + ([self.pair(depth_condition)] if self.config.use_depth else [])
        if image_rotary_emb is None:
            image_rotary_emb = self.rotary_embedding(frames, height, width, noisy_rgb.device)

        emb = backbone.time_embedding(backbone.time_proj(timestep).to(noisy_rgb.dtype), None)
        action_embeds, condition = self.embed_actions(noisy_actions), None
        if self.action_time_embed is not None:
            own = timestep if action_timestep is None else action_timestep
            action_embeds = (
                action_embeds + self.action_time_embed(backbone.time_proj(own).to(noisy_rgb.dtype))[:, None]
            )
        start, goal = rgb_condition[:, 0], rgb_condition[:, -1]
        if self.config.use_depth:
            start, goal = (
                torch.cat([start, depth_condition[:, 0]], dim=1),
                torch.cat([goal, depth_condition[:, -1]], dim=1),
            )
        condition_tokens = None
        if self.config.condition_tokens == "encoder":
            # The pooled vector is returned for the encoder's own regression loss only: the action tokens read the map.
            features = self.condition_encoder.feature_map(start, goal)
            condition = self.condition_encoder.head[2:](features)[:, None]
            condition_tokens = self.condition_sequence(features)
        elif self.condition_encoder is not None:
            condition = self.condition_encoder(start, goal)
            action_embeds = action_embeds + condition
            if self.condition_frames_proj is not None:
                emb = emb + self.condition_frames_proj(condition[:, 0])
        if self.config.condition_tokens == "patches":
            condition_tokens = self.condition_sequence(self.condition_patches(start, goal))
        if self.config.use_learned_positional_embeddings:
            self._check_learned_positions(frames, height, width)
        tokens = backbone.embedding_dropout(backbone.patch_embed(action_embeds, torch.cat(parts, dim=2)))
        horizon = noisy_actions.shape[1]
        action_tokens, visual_tokens = tokens[:, :horizon], tokens[:, horizon:]
        if condition_tokens is not None:
            action_tokens = torch.cat([action_tokens, condition_tokens], dim=1)
        for block in backbone.transformer_blocks:
            if torch.is_grad_enabled() and self.gradient_checkpointing:
                visual_tokens, action_tokens = self._gradient_checkpointing_func(
                    block, visual_tokens, action_tokens, emb, image_rotary_emb
                )
            else:
                visual_tokens, action_tokens = block(visual_tokens, action_tokens, emb, image_rotary_emb)
        visual_tokens = backbone.norm_final(visual_tokens)
        modulated = backbone.norm_out(visual_tokens, temb=emb)
        rgb = self._unpatchify(backbone.proj_out(modulated), batch, frames, height, width)
        depth = (
            self._unpatchify(self.depth_proj_out(modulated), batch, frames, height, width)
            if self.config.use_depth
            else None
        )
        action_tokens = action_tokens[:, :horizon]
        actions = self.action_proj_out(self.action_norm(action_tokens))
        return SWAMOutput(rgb, depth, actions, visual_tokens, action_tokens, condition)

    @property
    def learned_position_frames(self) -> int | None:
        return learned_position_frames(self.config)

    def _check_learned_positions(self, frames: int, height: int, width: int) -> None:
        """Learned positions exist for the sample's grid only: diffusers would silently put sincos ones in their place
        for another frame count, and refuses another size."""
        config = self.config
        expected = self.learned_position_frames
        if (frames, height, width) != (expected, config.sample_height, config.sample_width):
            raise ValueError(
                f"this backbone's learned positional embeddings (CogVideoX-5b-I2V) cover {expected} latent frames "
                f"({config.sample_frames} video frames) of {config.sample_height}x{config.sample_width} latents; got "
                f"{frames} frames of {height}x{width}"
            )

    def refine_actions(self, action_tokens: torch.Tensor, visual_tokens: torch.Tensor) -> torch.Tensor:
        """VGAR and the action head: clean standardised actions [B, N, 2] from the final-layer tokens."""
        if self.vgar is None:
            raise ValueError("this model was built without VGAR (use_vgar=False)")
        return self.vgar(action_tokens, visual_tokens)

    def _unpatchify(self, patches: torch.Tensor, batch: int, frames: int, height: int, width: int) -> torch.Tensor:
        p = self.config.patch_size
        output = patches.reshape(batch, frames, height // p, width // p, -1, p, p)
        return output.permute(0, 1, 4, 2, 5, 3, 6).flatten(5, 6).flatten(3, 4)
