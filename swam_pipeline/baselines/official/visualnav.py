"""GNM, ViNT and NoMaD at the architectures of their released checkpoints (visualnav-transformer, MIT licence).

Module names and shapes are those of `gnm_large.pth`, `vint.pth` and `nomad.pth`, so that a released file loads with
`strict=True` and no missing or unexpected key; the forward passes compute what the reference classes compute
(tests/test_official_parity.py runs both on the same weights). The EfficientNet-B0 trunks are efficientnet_pytorch's
own, the library the released models were built with; GNM's MobileNetV2 trunk follows torchvision's module layout.

    gnm = GNM()                                    # context 5, 5 waypoints with (cos, sin) of yaw, 85x64 frames
    distance, waypoints = gnm(context, goal)       # context [B, 3 * 6, 64, 85], goal [B, 3, 64, 85]
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin
from torch import nn

from swam_pipeline.baselines.official.unet1d import ConditionalUnet1D


def _efficientnet(name: str, in_channels: int) -> nn.Module:
    try:
        from efficientnet_pytorch import EfficientNet
    except ImportError:  # pragma: no cover - a declared dependency
        raise ImportError(
            "the released ViNT and NoMaD need efficientnet_pytorch: pip install efficientnet-pytorch==0.7.1"
        )
    return EfficientNet.from_name(name, in_channels=in_channels)


def replace_batch_norm_with_group_norm(module: nn.Module, features_per_group: int = 16) -> nn.Module:
    """Every BatchNorm2d in `module` replaced by a GroupNorm of num_features // 16 groups, as NoMaD's trunks are."""
    for name, child in list(module.named_children()):
        if isinstance(child, nn.BatchNorm2d):
            setattr(module, name, nn.GroupNorm(child.num_features // features_per_group, child.num_features))
        else:
            replace_batch_norm_with_group_norm(child, features_per_group)
    return module


class PositionalEncoding(nn.Module):
    """Sinusoidal positions added to a token sequence (kept as the `pos_enc` buffer the checkpoints hold)."""

    def __init__(self, d_model: int, max_seq_len: int):
        super().__init__()
        pos_enc = torch.zeros(max_seq_len, d_model)
        position = torch.arange(0, max_seq_len, dtype=torch.float).unsqueeze(1)
        div_term = torch.exp(torch.arange(0, d_model, 2).float() * (-math.log(10000.0) / d_model))
        pos_enc[:, 0::2] = torch.sin(position * div_term)
        pos_enc[:, 1::2] = torch.cos(position * div_term)
        self.register_buffer("pos_enc", pos_enc.unsqueeze(0))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.pos_enc[:, : x.size(1), :]


def _encoder_layer(width: int, heads: int, ff_factor: int) -> nn.TransformerEncoderLayer:
    return nn.TransformerEncoderLayer(
        d_model=width,
        nhead=heads,
        dim_feedforward=ff_factor * width,
        activation="gelu",
        batch_first=True,
        norm_first=True,
    )


def _encode_with_efficientnet(trunk: nn.Module, images: torch.Tensor) -> torch.Tensor:
    encoding = trunk._avg_pooling(trunk.extract_features(images))
    if trunk._global_params.include_top:
        encoding = trunk._dropout(encoding.flatten(start_dim=1))
    return encoding


def _waypoints(flat: torch.Tensor, horizon: int, learn_angle: bool) -> torch.Tensor:
    """[B, horizon, 2 or 4]: the head's position deltas summed into waypoints, its (cos, sin) normalised."""
    actions = flat.reshape(flat.shape[0], horizon, 4 if learn_angle else 2)
    positions = torch.cumsum(actions[:, :, :2], dim=1)
    if not learn_angle:
        return positions
    return torch.cat([positions, F.normalize(actions[:, :, 2:], dim=-1)], dim=-1)


# GNM's trunk: torchvision's MobileNetV2 (inverted residuals; t, c, n, s per stage), stacked frames as its input.
_MOBILENET_STAGES = (
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
)
MOBILENET_LAST_CHANNEL = 1280


class ConvNormActivation(nn.Sequential):
    """Conv2d, BatchNorm2d, ReLU6 as torchvision's ConvNormActivation numbers them (0, 1, 2)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1, groups: int = 1):
        padding = (kernel_size - 1) // 2
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding, groups=groups, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU6(inplace=True),
        )


class InvertedResidual(nn.Module):
    """torchvision's MobileNetV2 block: expand (unless t = 1), depthwise, project; residual where shapes allow."""

    def __init__(self, in_channels: int, out_channels: int, stride: int, expand_ratio: int):
        super().__init__()
        hidden = int(round(in_channels * expand_ratio))
        self.use_res_connect = stride == 1 and in_channels == out_channels
        layers: list[nn.Module] = []
        if expand_ratio != 1:
            layers.append(ConvNormActivation(in_channels, hidden, kernel_size=1))
        layers += [
            ConvNormActivation(hidden, hidden, stride=stride, groups=hidden),
            nn.Conv2d(hidden, out_channels, 1, 1, 0, bias=False),
            nn.BatchNorm2d(out_channels),
        ]
        self.conv = nn.Sequential(*layers)
        self.out_channels = out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv(x) if self.use_res_connect else self.conv(x)


def mobilenet_features(num_images: int) -> nn.Sequential:
    """MobileNetV2's `features` for `num_images` RGB frames stacked on the channel axis (width 1, rounding 8)."""
    layers: list[nn.Module] = [ConvNormActivation(num_images * 3, 32, stride=2)]
    channels = 32
    for expand, out_channels, repeats, stride in _MOBILENET_STAGES:
        for index in range(repeats):
            layers.append(InvertedResidual(channels, out_channels, stride if index == 0 else 1, expand))
            channels = out_channels
    layers.append(ConvNormActivation(channels, MOBILENET_LAST_CHANNEL, kernel_size=1))
    return nn.Sequential(*layers)


class GNM(ModelMixin, ConfigMixin):
    """GNM: a MobileNetV2 over the context frames, another over context and goal stacked, an MLP to a temporal
    distance and `len_traj_pred` waypoints (with the normalised (cos, sin) of yaw when `learn_angle`)."""

    @register_to_config
    def __init__(
        self,
        context_size: int = 5,
        len_traj_pred: int = 5,
        learn_angle: bool = True,
        obs_encoding_size: int = 1024,
        goal_encoding_size: int = 1024,
    ):
        super().__init__()
        self.obs_mobilenet = mobilenet_features(1 + context_size)
        self.compress_observation = nn.Sequential(nn.Linear(MOBILENET_LAST_CHANNEL, obs_encoding_size), nn.ReLU())
        self.goal_mobilenet = mobilenet_features(2 + context_size)
        self.compress_goal = nn.Sequential(
            nn.Linear(MOBILENET_LAST_CHANNEL, 1024), nn.ReLU(), nn.Linear(1024, goal_encoding_size), nn.ReLU()
        )
        self.linear_layers = nn.Sequential(
            nn.Linear(goal_encoding_size + obs_encoding_size, 256), nn.ReLU(), nn.Linear(256, 32), nn.ReLU()
        )
        self.dist_predictor = nn.Sequential(nn.Linear(32, 1))
        self.action_predictor = nn.Sequential(nn.Linear(32, len_traj_pred * (4 if learn_angle else 2)))

    def forward(self, obs_img: torch.Tensor, goal_img: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(distance [B, 1], waypoints [B, len_traj_pred, 4 or 2]) for context frames [B, 3 * (context + 1), H, W]
        (oldest first) and a goal [B, 3, H, W], both normalised by ImageNet's mean and std."""
        obs = torch.flatten(F.adaptive_avg_pool2d(self.obs_mobilenet(obs_img), (1, 1)), 1)
        goal = self.goal_mobilenet(torch.cat([obs_img, goal_img], dim=1))
        goal = torch.flatten(F.adaptive_avg_pool2d(goal, (1, 1)), 1)
        z = self.linear_layers(torch.cat([self.compress_observation(obs), self.compress_goal(goal)], dim=1))
        return self.dist_predictor(z), _waypoints(
            self.action_predictor(z), self.config.len_traj_pred, self.config.learn_angle
        )


class MultiLayerDecoder(nn.Module):
    """ViNT's transformer over the context and goal tokens, then an MLP of the flattened tokens to 32 features."""

    def __init__(
        self, embed_dim: int, seq_len: int, output_layers: list[int], nhead: int, num_layers: int, ff_dim_factor: int
    ):
        super().__init__()
        self.positional_encoding = PositionalEncoding(embed_dim, max_seq_len=seq_len)
        # The checkpoints hold this template layer's weights beside its copies in sa_decoder, so it stays a module.
        self.sa_layer = _encoder_layer(embed_dim, nhead, ff_dim_factor)
        self.sa_decoder = nn.TransformerEncoder(self.sa_layer, num_layers=num_layers, enable_nested_tensor=False)
        widths = [seq_len * embed_dim, embed_dim, *output_layers]
        self.output_layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.sa_decoder(self.positional_encoding(x)).reshape(x.shape[0], -1)
        for layer in self.output_layers:
            x = F.relu(layer(x))
        return x


class _ContextAndGoalEncoders(nn.Module):
    """EfficientNet encoders shared by ViNT and NoMaD: one per context frame, one over the newest frame and the goal
    stacked; each compressed to the token width."""

    def _build_encoders(self, obs_encoder_name: str, width: int, goal_channels: int) -> None:
        self.obs_encoder = _efficientnet(obs_encoder_name, 3)
        self.goal_encoder = _efficientnet("efficientnet-b0", goal_channels)
        obs_features, goal_features = self.obs_encoder._fc.in_features, self.goal_encoder._fc.in_features
        self.compress_obs_enc = nn.Linear(obs_features, width) if obs_features != width else nn.Identity()
        self.compress_goal_enc = nn.Linear(goal_features, width) if goal_features != width else nn.Identity()

    def _tokens(self, obs_img: torch.Tensor, goal_input: torch.Tensor, context_size: int, width: int) -> torch.Tensor:
        """[B, context + 2, width]: one token per context frame, oldest first, then the goal's."""
        goal = self.compress_goal_enc(_encode_with_efficientnet(self.goal_encoder, goal_input))
        goal = goal.unsqueeze(1) if goal.dim() == 2 else goal
        frames = torch.concat(torch.split(obs_img, 3, dim=1), dim=0)
        obs = self.compress_obs_enc(_encode_with_efficientnet(self.obs_encoder, frames))
        obs = torch.transpose(obs.reshape(context_size + 1, -1, width), 0, 1)
        return torch.cat((obs, goal), dim=1)


class ViNT(_ContextAndGoalEncoders, ModelMixin, ConfigMixin):
    """ViNT: EfficientNet-B0 tokens of the context frames and of the newest frame with the goal, a transformer, an
    MLP to a temporal distance and waypoints."""

    @register_to_config
    def __init__(
        self,
        context_size: int = 5,
        len_traj_pred: int = 5,
        learn_angle: bool = True,
        obs_encoder_name: str = "efficientnet-b0",
        obs_encoding_size: int = 512,
        late_fusion: bool = False,
        mha_num_attention_heads: int = 4,
        mha_num_attention_layers: int = 4,
        mha_ff_dim_factor: int = 4,
    ):
        super().__init__()
        self._build_encoders(obs_encoder_name, obs_encoding_size, 3 if late_fusion else 6)
        self.decoder = MultiLayerDecoder(
            embed_dim=obs_encoding_size,
            seq_len=context_size + 2,
            output_layers=[256, 128, 64, 32],
            nhead=mha_num_attention_heads,
            num_layers=mha_num_attention_layers,
            ff_dim_factor=mha_ff_dim_factor,
        )
        self.dist_predictor = nn.Sequential(nn.Linear(32, 1))
        self.action_predictor = nn.Sequential(nn.Linear(32, len_traj_pred * (4 if learn_angle else 2)))

    def forward(self, obs_img: torch.Tensor, goal_img: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(distance [B, 1], waypoints [B, len_traj_pred, 4 or 2]), inputs as GNM's."""
        config = self.config
        goal_input = (
            goal_img if config.late_fusion else torch.cat([obs_img[:, 3 * config.context_size :], goal_img], 1)
        )
        tokens = self._tokens(obs_img, goal_input, config.context_size, config.obs_encoding_size)
        features = self.decoder(tokens)
        return self.dist_predictor(features), _waypoints(
            self.action_predictor(features), config.len_traj_pred, config.learn_angle
        )


class NoMaDVisionEncoder(_ContextAndGoalEncoders):
    """NoMaD's observation and goal encoder (the reference's NoMaD_ViNT): GroupNorm EfficientNets, a transformer
    whose goal token can be masked out (goal-free exploration), the tokens averaged into one context vector."""

    def __init__(
        self,
        context_size: int = 3,
        obs_encoder_name: str = "efficientnet-b0",
        obs_encoding_size: int = 256,
        mha_num_attention_heads: int = 4,
        mha_num_attention_layers: int = 4,
        mha_ff_dim_factor: int = 4,
    ):
        super().__init__()
        self.context_size, self.obs_encoding_size = context_size, obs_encoding_size
        self._build_encoders(obs_encoder_name, obs_encoding_size, 6)
        replace_batch_norm_with_group_norm(self.obs_encoder)
        replace_batch_norm_with_group_norm(self.goal_encoder)
        self.positional_encoding = PositionalEncoding(obs_encoding_size, max_seq_len=context_size + 2)
        self.sa_layer = _encoder_layer(obs_encoding_size, mha_num_attention_heads, mha_ff_dim_factor)
        self.sa_encoder = nn.TransformerEncoder(
            self.sa_layer, num_layers=mha_num_attention_layers, enable_nested_tensor=False
        )
        tokens = context_size + 2
        # Row 0: nothing masked; row 1: the goal token masked and the mean over the others rescaled to match.
        self.register_buffer(
            "key_padding_masks", torch.tensor([[False] * tokens, [False] * (tokens - 1) + [True]]), persistent=False
        )
        self.register_buffer(
            "mean_weights",
            torch.tensor([[1.0] * tokens, [tokens / (tokens - 1)] * (tokens - 1) + [0.0]]),
            persistent=False,
        )

    def forward(
        self, obs_img: torch.Tensor, goal_img: torch.Tensor, input_goal_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """[B, obs_encoding_size] for context frames [B, 3 * (context + 1), H, W], a goal [B, 3, H, W] and
        `input_goal_mask` [B] (1 where the goal is ignored)."""
        goal_input = torch.cat([obs_img[:, 3 * self.context_size :], goal_img], dim=1)
        tokens = self.positional_encoding(self._tokens(obs_img, goal_input, self.context_size, self.obs_encoding_size))
        if input_goal_mask is None:
            return torch.mean(self.sa_encoder(tokens), dim=1)
        rows = input_goal_mask.long().to(tokens.device)
        encoded = self.sa_encoder(tokens, src_key_padding_mask=self.key_padding_masks.index_select(0, rows))
        return torch.mean(encoded * self.mean_weights.index_select(0, rows).unsqueeze(-1), dim=1)


class DenseNetwork(nn.Module):
    """NoMaD's temporal-distance head."""

    def __init__(self, embedding_dim: int):
        super().__init__()
        self.embedding_dim = embedding_dim
        self.network = nn.Sequential(
            nn.Linear(embedding_dim, embedding_dim // 4),
            nn.ReLU(),
            nn.Linear(embedding_dim // 4, embedding_dim // 16),
            nn.ReLU(),
            nn.Linear(embedding_dim // 16, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.network(x.reshape(-1, self.embedding_dim))


class NoMaD(ModelMixin, ConfigMixin):
    """NoMaD: the vision encoder, diffusion_policy's 1-D conditional U-Net predicting the noise of `len_traj_pred`
    normalised (dx, dy) steps, and the distance head; sampled by DDPM over `num_diffusion_iters` steps."""

    @register_to_config
    def __init__(
        self,
        context_size: int = 3,
        encoding_size: int = 256,
        obs_encoder_name: str = "efficientnet-b0",
        mha_num_attention_heads: int = 4,
        mha_num_attention_layers: int = 4,
        mha_ff_dim_factor: int = 4,
        down_dims: tuple[int, ...] = (64, 128, 256),
        cond_predict_scale: bool = False,
        len_traj_pred: int = 8,
        num_diffusion_iters: int = 10,
    ):
        super().__init__()
        self.vision_encoder = NoMaDVisionEncoder(
            context_size,
            obs_encoder_name,
            encoding_size,
            mha_num_attention_heads,
            mha_num_attention_layers,
            mha_ff_dim_factor,
        )
        self.noise_pred_net = ConditionalUnet1D(
            input_dim=2,
            global_cond_dim=encoding_size,
            down_dims=list(down_dims),
            cond_predict_scale=cond_predict_scale,
        )
        self.dist_pred_net = DenseNetwork(encoding_size)

    def forward(
        self, obs_img: torch.Tensor, goal_img: torch.Tensor, input_goal_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The context vector [B, encoding_size] (the noise and distance heads are called as modules)."""
        return self.vision_encoder(obs_img, goal_img, input_goal_mask)
