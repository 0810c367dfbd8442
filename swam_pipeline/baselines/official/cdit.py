"""NWM's Conditional Diffusion Transformer (CDiT, facebookresearch/nwm, CC-BY-NC licence) at the released sizes.

The module names and shapes are those of NWM's checkpoints (`cdit_xl_100000.pth.tar`, weights under `ckp["ema"]`),
so they load with `strict=True`; the attention, MLP and patch embedding follow timm's layers with timm's names
(`qkv`, `proj`, `fc1`, `fc2`, `x_embedder.proj`) without depending on timm. A frame is predicted in the latent
space of Stability's sd-vae-ft-ema (4 channels, 1/8 of the frame, scaled by 0.18215), conditioned on the latents of
`context_size` past frames, a diffusion step, the action (dx, dy, dyaw) and the time offset of the predicted frame.

    model = CDiT.from_size("CDiT-XL/2", context_size=4, input_size=28)      # 224-pixel frames
    eps_and_sigma = model(x, t, y, x_cond, rel_t)   # x [B, 4, 28, 28], x_cond [B, 4, 4, 28, 28] -> [B, 8, 28, 28]
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin
from torch import nn

# name -> (depth, hidden size, patch size, heads), as NWM's CDiT_models.
CDIT_SIZES = {
    "CDiT-XL/2": (28, 1152, 2, 16),
    "CDiT-L/2": (24, 1024, 2, 16),
    "CDiT-B/2": (12, 768, 2, 12),
    "CDiT-S/2": (12, 384, 2, 6),
}
SD_VAE_SCALING = 0.18215


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


class PatchEmbed(nn.Module):
    """timm's PatchEmbed without a norm: a strided convolution, then tokens [B, patches, width]."""

    def __init__(self, img_size: int, patch_size: int, in_chans: int, embed_dim: int):
        super().__init__()
        self.img_size, self.patch_size = (img_size, img_size), (patch_size, patch_size)
        self.num_patches = (img_size // patch_size) ** 2
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if tuple(x.shape[-2:]) != self.img_size:
            raise ValueError(f"CDiT: latents of {tuple(x.shape[-2:])}, the model takes {self.img_size}")
        return self.proj(x).flatten(2).transpose(1, 2)


class Attention(nn.Module):
    """timm's Attention (qkv bias, no q/k norm), through torch's scaled_dot_product_attention as timm's fused path."""

    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        self.num_heads, self.head_dim = num_heads, dim // num_heads
        self.qkv = nn.Linear(dim, dim * 3, bias=True)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, tokens, width = x.shape
        q, k, v = self.qkv(x).reshape(batch, tokens, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        x = F.scaled_dot_product_attention(q, k, v)
        return self.proj(x.transpose(1, 2).reshape(batch, tokens, width))


class Mlp(nn.Module):
    """timm's Mlp with tanh-approximated GELU."""

    def __init__(self, in_features: int, hidden_features: int):
        super().__init__()
        self.fc1 = nn.Linear(in_features, hidden_features)
        self.act = nn.GELU(approximate="tanh")
        self.fc2 = nn.Linear(hidden_features, in_features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class TimestepEmbedder(nn.Module):
    """A scalar (a diffusion step, a time offset, one action component) as sinusoids, then an MLP."""

    def __init__(self, hidden_size: int, frequency_embedding_size: int = 256):
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(frequency_embedding_size, hidden_size, bias=True),
            nn.SiLU(),
            nn.Linear(hidden_size, hidden_size, bias=True),
        )
        self.frequency_embedding_size = frequency_embedding_size

    @staticmethod
    def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000) -> torch.Tensor:
        half = dim // 2
        freqs = torch.exp(-math.log(max_period) * torch.arange(0, half, dtype=torch.float32) / half).to(t.device)
        args = t.float() * freqs[None]
        embedding = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
        if dim % 2:
            embedding = torch.cat([embedding, torch.zeros_like(embedding[:, :1])], dim=-1)
        return embedding

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.timestep_embedding(t, self.frequency_embedding_size))


class ActionEmbedder(nn.Module):
    """(dx, dy, dyaw), each embedded as a scalar into a third of the width."""

    def __init__(self, hidden_size: int, frequency_embedding_size: int = 256):
        super().__init__()
        third = hidden_size // 3
        self.x_emb = TimestepEmbedder(third, frequency_embedding_size)
        self.y_emb = TimestepEmbedder(third, frequency_embedding_size)
        self.angle_emb = TimestepEmbedder(hidden_size - 2 * third, frequency_embedding_size)

    def forward(self, xya: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.x_emb(xya[..., 0:1]), self.y_emb(xya[..., 1:2]), self.angle_emb(xya[..., 2:3])], dim=-1)


class CDiTBlock(nn.Module):
    """Self-attention over the predicted frame's tokens, cross-attention to the context frames' tokens, an MLP; all
    three modulated and gated by the condition (adaLN-Zero, 11 vectors)."""

    def __init__(self, hidden_size: int, num_heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.attn = Attention(hidden_size, num_heads=num_heads)
        self.norm2 = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.norm_cond = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.cttn = nn.MultiheadAttention(
            hidden_size, num_heads=num_heads, add_bias_kv=True, bias=True, batch_first=True
        )
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_size, 11 * hidden_size, bias=True))
        self.norm3 = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.mlp = Mlp(hidden_size, int(hidden_size * mlp_ratio))

    def forward(self, x: torch.Tensor, c: torch.Tensor, x_cond: torch.Tensor) -> torch.Tensor:
        (
            shift_msa,
            scale_msa,
            gate_msa,
            shift_cond,
            scale_cond,
            shift_ca,
            scale_ca,
            gate_ca,
            shift_mlp,
            scale_mlp,
            gate_mlp,
        ) = self.adaLN_modulation(c).chunk(11, dim=1)
        x = x + gate_msa.unsqueeze(1) * self.attn(modulate(self.norm1(x), shift_msa, scale_msa))
        context = modulate(self.norm_cond(x_cond), shift_cond, scale_cond)
        query = modulate(self.norm2(x), shift_ca, scale_ca)
        x = x + gate_ca.unsqueeze(1) * self.cttn(query=query, key=context, value=context, need_weights=False)[0]
        return x + gate_mlp.unsqueeze(1) * self.mlp(modulate(self.norm3(x), shift_mlp, scale_mlp))


class FinalLayer(nn.Module):
    def __init__(self, hidden_size: int, patch_size: int, out_channels: int):
        super().__init__()
        self.norm_final = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.linear = nn.Linear(hidden_size, patch_size * patch_size * out_channels, bias=True)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_size, 2 * hidden_size, bias=True))

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift, scale = self.adaLN_modulation(c).chunk(2, dim=1)
        return self.linear(modulate(self.norm_final(x), shift, scale))


class CDiT(ModelMixin, ConfigMixin):
    """NWM's world model: the noise (and, with `learn_sigma`, the variance) of a future frame's latents."""

    @register_to_config
    def __init__(
        self,
        input_size: int = 28,
        context_size: int = 4,
        patch_size: int = 2,
        in_channels: int = 4,
        hidden_size: int = 1152,
        depth: int = 28,
        num_heads: int = 16,
        mlp_ratio: float = 4.0,
        learn_sigma: bool = True,
    ):
        super().__init__()
        self.out_channels = in_channels * 2 if learn_sigma else in_channels
        self.x_embedder = PatchEmbed(input_size, patch_size, in_channels, hidden_size)
        self.t_embedder = TimestepEmbedder(hidden_size)
        self.y_embedder = ActionEmbedder(hidden_size)
        self.pos_embed = nn.Parameter(torch.zeros(context_size + 1, self.x_embedder.num_patches, hidden_size))
        self.blocks = nn.ModuleList(CDiTBlock(hidden_size, num_heads, mlp_ratio=mlp_ratio) for _ in range(depth))
        self.final_layer = FinalLayer(hidden_size, patch_size, self.out_channels)
        self.time_embedder = TimestepEmbedder(hidden_size)

    @classmethod
    def from_size(cls, name: str, **kwargs) -> CDiT:
        """A CDiT of one of NWM's sizes ("CDiT-XL/2", "CDiT-L/2", "CDiT-B/2", "CDiT-S/2")."""
        if name not in CDIT_SIZES:
            raise ValueError(f"CDiT: no size {name!r}; the released sizes are {', '.join(CDIT_SIZES)}")
        depth, hidden_size, patch_size, num_heads = CDIT_SIZES[name]
        return cls(depth=depth, hidden_size=hidden_size, patch_size=patch_size, num_heads=num_heads, **kwargs)

    def unpatchify(self, x: torch.Tensor) -> torch.Tensor:
        patch, channels = self.config.patch_size, self.out_channels
        side = int(x.shape[1] ** 0.5)
        x = torch.einsum("nhwpqc->nchpwq", x.reshape(x.shape[0], side, side, patch, patch, channels))
        return x.reshape(x.shape[0], channels, side * patch, side * patch)

    def forward(
        self, x: torch.Tensor, t: torch.Tensor, y: torch.Tensor, x_cond: torch.Tensor, rel_t: torch.Tensor
    ) -> torch.Tensor:
        """[B, out_channels, S, S] for x, noisy latents [B, C, S, S]; t, diffusion steps [B]; y, actions [B, 3];
        x_cond, the context's latents [B, context_size, C, S, S]; rel_t, the predicted frame's offset in time [B]."""
        context_size = self.config.context_size
        x = self.x_embedder(x) + self.pos_embed[context_size:]
        x_cond = self.x_embedder(x_cond.flatten(0, 1)).unflatten(0, (x_cond.shape[0], x_cond.shape[1]))
        x_cond = (x_cond + self.pos_embed[:context_size]).flatten(1, 2)
        c = self.t_embedder(t[..., None]) + self.time_embedder(rel_t[..., None]) + self.y_embedder(y)
        for block in self.blocks:
            x = block(x, c, x_cond)
        return self.unpatchify(self.final_layer(x, c))
