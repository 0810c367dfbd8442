"""Visual-Guided Action Refinement (the paper's Sec. 3.3), exactly as written there:

    C = CrossAttn(LN(X_a), LN(X_v), LN(X_v))
    G = sigmoid(MLP([LN(X_a); C]))
    X_a' = X_a + G * W(C)

and an action head that decodes X_a' into the 8 planar actions.
"""

from __future__ import annotations

import torch
from torch import nn


class VGAR(nn.Module):
    def __init__(self, dim: int, num_heads: int, action_dim: int = 2, norm_eps: float = 1e-5):
        super().__init__()
        self.norm_actions = nn.LayerNorm(dim, eps=norm_eps)
        self.norm_visual = nn.LayerNorm(dim, eps=norm_eps)
        self.cross_attention = nn.MultiheadAttention(dim, num_heads, batch_first=True)
        self.gate = nn.Sequential(nn.Linear(2 * dim, dim), nn.SiLU(), nn.Linear(dim, dim))
        self.projection = nn.Linear(dim, dim)
        self.action_head = nn.Sequential(
            nn.LayerNorm(dim, eps=norm_eps), nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, action_dim)
        )
        # New modules start at zero (the paper's initialisation): W(C) = 0 leaves X_a unchanged.
        nn.init.zeros_(self.projection.weight)
        nn.init.zeros_(self.projection.bias)

    def refine(self, action_tokens: torch.Tensor, visual_tokens: torch.Tensor) -> torch.Tensor:
        """X_a' [B, N, D] from X_a [B, N, D] and X_v [B, L, D]."""
        query = self.norm_actions(action_tokens)
        context = self.norm_visual(visual_tokens)
        attended, _ = self.cross_attention(query, context, context, need_weights=False)
        gate = torch.sigmoid(self.gate(torch.cat([query, attended], dim=-1)))
        return action_tokens + gate * self.projection(attended)

    def forward(self, action_tokens: torch.Tensor, visual_tokens: torch.Tensor) -> torch.Tensor:
        """The refined actions [B, N, 2] (clean, normalised)."""
        return self.action_head(self.refine(action_tokens, visual_tokens))
