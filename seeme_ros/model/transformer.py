"""Pre-norm transformer blocks (self-attention, optional cross-attention, feed-forward) on scaled_dot_product_attention.

A lean replacement for nn.TransformerEncoder/DecoderLayer: on 2 CPU cores the per-op overhead of those layers
dominates the 20-step DDIM loop (measured: 4 decoder layers on 5 tokens 2.0 ms vs 0.94 ms with these blocks).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class Attention(nn.Module):
    def __init__(self, d: int, heads: int, cross: bool):
        super().__init__()
        if d % heads:
            raise ValueError(f"width {d} is not divisible by {heads} heads")
        self.heads = heads
        self.cross = cross
        if cross:
            self.q = nn.Linear(d, d)
            self.kv = nn.Linear(d, 2 * d)
        else:
            self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        B, T, D = x.shape
        return x.view(B, T, self.heads, D // self.heads).transpose(1, 2)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None, mask: torch.Tensor | None = None):
        """x (B, T, d); memory (B, S, d) for cross-attention; mask (B, S) bool, True = attend."""
        if self.cross:
            q = self.q(x)
            k, v = self.kv(memory).chunk(2, dim=-1)
        else:
            q, k, v = self.qkv(x).chunk(3, dim=-1)
        attn_mask = None if mask is None else mask[:, None, None, :]
        y = F.scaled_dot_product_attention(self._split(q), self._split(k), self._split(v), attn_mask=attn_mask)
        B, T, D = x.shape
        return self.out(y.transpose(1, 2).reshape(B, T, D))


class Block(nn.Module):
    """x + SelfAttn(LN x); [x + CrossAttn(LN x, memory)]; x + FFN(LN x)."""

    def __init__(self, d: int, heads: int, ff_dim: int, dropout: float, cross: bool):
        super().__init__()
        self.norm1 = nn.LayerNorm(d)
        self.self_attn = Attention(d, heads, cross=False)
        self.norm2 = nn.LayerNorm(d) if cross else None
        self.cross_attn = Attention(d, heads, cross=True) if cross else None
        self.norm3 = nn.LayerNorm(d)
        self.ff = nn.Sequential(nn.Linear(d, ff_dim), nn.GELU(), nn.Linear(ff_dim, d))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None, mask: torch.Tensor | None = None):
        x = x + self.drop(self.self_attn(self.norm1(x), mask=mask))
        if self.cross_attn is not None:
            x = x + self.drop(self.cross_attn(self.norm2(x), memory))
        return x + self.drop(self.ff(self.norm3(x)))


class Stack(nn.Module):
    """`layers` blocks and a final LayerNorm."""

    def __init__(self, d: int, heads: int, ff_dim: int, dropout: float, layers: int, cross: bool):
        super().__init__()
        self.blocks = nn.ModuleList([Block(d, heads, ff_dim, dropout, cross) for _ in range(layers)])
        self.norm = nn.LayerNorm(d)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None, mask: torch.Tensor | None = None):
        for block in self.blocks:
            x = block(x, memory, mask)
        return self.norm(x)
