"""Dense multi-head attention with edge features injected into the keys and values (HiVT / QCNet style).

``nn.TransformerEncoderLayer`` cannot take a per-pair feature; here k_ij = W_k x_j + W_kr r_ij and
v_ij = W_v x_j + W_vr r_ij, with an explicit (B, Q, K) pair mask. Queries without any valid key get a
zero update, so padding never produces NaN.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["RelativeAttentionLayer"]


class RelativeAttentionLayer(nn.Module):
    """Pre-norm attention block: x <- x + Attn(x, ctx, r); x <- x + FFN(x); padded queries stay zero."""

    def __init__(self, dim: int, num_heads: int, ff_dim: int, dropout: float, *,
                 use_edges: bool = True) -> None:
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"dim ({dim}) must be divisible by num_heads ({num_heads})")
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.norm_q = nn.LayerNorm(dim)
        self.norm_kv = nn.LayerNorm(dim)
        self.to_q = nn.Linear(dim, dim)
        self.to_k = nn.Linear(dim, dim, bias=False)
        self.to_v = nn.Linear(dim, dim)
        self.use_edges = use_edges
        if use_edges:
            self.norm_r = nn.LayerNorm(dim)
            self.to_k_r = nn.Linear(dim, dim, bias=False)
            self.to_v_r = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)
        self.drop = nn.Dropout(dropout)
        self.norm_ff = nn.LayerNorm(dim)
        self.ff = nn.Sequential(nn.Linear(dim, ff_dim), nn.ReLU(inplace=True), nn.Dropout(dropout),
                                nn.Linear(ff_dim, dim))

    def forward(self, x: Tensor, context: Tensor, edges: Tensor | None, pair_mask: Tensor,
                query_mask: Tensor) -> Tensor:
        """``x`` (B, Q, D) queries, ``context`` (B, K, D) keys/values shared by all queries or
        (B, Q, K, D) one key set per query, ``edges`` (B, Q, K, D) or None,
        ``pair_mask`` (B, Q, K) bool (True = attend), ``query_mask`` (B, Q) -> (B, Q, D)."""
        b, q, d = x.shape
        k = context.shape[-2]
        per_query = context.dim() == 4
        h, hd = self.num_heads, self.head_dim
        xq = self.norm_q(x)
        ctx = self.norm_kv(context)
        query = self.to_q(xq).view(b, q, 1, h, hd)
        key = self.to_k(ctx).view(b, q if per_query else 1, k, h, hd)
        value = self.to_v(ctx).view(b, q if per_query else 1, k, h, hd)
        if self.use_edges:
            if edges is None:
                raise ValueError("this attention layer was built with edge features; edges is None")
            r = self.norm_r(edges)
            key = key + self.to_k_r(r).view(b, q, k, h, hd)
            value = value + self.to_v_r(r).view(b, q, k, h, hd)
        logits = (query * key).sum(-1) / math.sqrt(hd)  # (B, Q, K, h)
        mask = pair_mask[..., None]
        any_key = pair_mask.any(-1)[..., None, None]  # (B, Q, 1, 1)
        logits = logits.masked_fill(~mask, float("-inf")).masked_fill(~any_key, 0.0)
        attn = torch.softmax(logits, dim=2) * mask.to(logits.dtype)
        attn = self.drop(attn)
        agg = (attn[..., None] * value).sum(2).reshape(b, q, d)  # (B, Q, D)
        x = x + self.drop(self.out(agg))
        x = x + self.drop(self.ff(self.norm_ff(x)))
        return torch.where(query_mask[..., None], x, torch.zeros_like(x))
