"""Shared network blocks of the MotionS models (paper §3, DESIGN §6).

Every block here exports with ``torch.onnx.export(dynamo=True, opset_version=18)`` to plain
ai.onnx ops (MatMul, Softmax, LayerNormalization, Erf, Sigmoid, Sin, Cos, Where, ...):
attention is written out as matmul + softmax (no ``nn.MultiheadAttention``, no
``F.scaled_dot_product_attention``), GELU is written with ``torch.erf`` (the ONNX ``Gelu``
op only exists from opset 20, which we may not use).

Shape glossary: B batch, T frames, N joint tokens, L / Lq / Lk sequence lengths, C channels,
H heads, d = C / H per-head width. Blocks are batched over any leading dims ``...``.

Blocks
- :class:`GraphConv`: ``τ' = Â τ W`` (paper Eq. 7) with a fixed normalised adjacency Â.
- :class:`TopologyTokens`: the learnable topology-encoded tokens (TET) τ, refined by a GCL.
- :func:`adain`: AdaIN of canonical motion features with a style embedding (μ, σ).
- :class:`MultiHeadAttention`, :class:`FeedForward`, :class:`TransformerEncoderLayer`,
  :class:`TransformerDecoderLayer` (pre-LN), :class:`DropPath` (stochastic depth).
- :class:`SinusoidalPositionalEncoding` (a float time / frame index → C), the
  :class:`TimestepEmbedding` (diffusion step s → C) and :class:`AdaLN` (shift / scale from an
  embedding, DiT-style, zero-initialised).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from motions_runtime.errors import MotionsError

__all__ = [
    "AdaLN",
    "DropPath",
    "FeedForward",
    "GraphConv",
    "MultiHeadAttention",
    "SinusoidalPositionalEncoding",
    "TimestepEmbedding",
    "TopologyTokens",
    "TransformerDecoderLayer",
    "TransformerEncoderLayer",
    "adain",
    "gelu",
    "normalized_adjacency",
]

_MASK_VALUE = -1e9  # finite, so a fully masked row gives a uniform softmax instead of NaN

#: :class:`MultiHeadAttention` keeps the heads in the channel axis (no per-head Transposes)
#: when the keys are a static count Lk with heads·Lk at most this (D's cross-attention to
#: [f_p, f_m[t]]); larger or dynamic Lk takes the split-heads path (measured: at Lk = 23
#: the H-fold larger products cost more than the Transposes they save).
MERGED_HEADS_MAX_KEYS = 16


# ----------------------------------------------------------------------------- graph


def normalized_adjacency(a: np.ndarray, self_loops: bool = True) -> np.ndarray:
    """``D^-1/2 (A + I) D^-1/2`` of a symmetric 0/1 adjacency ``a`` (N, N) → float32 (N, N).

    Same normalisation as :meth:`motions_runtime.skeleton.Skeleton.adjacency` (paper Eq. 7),
    for graphs that are not a skeleton's parent links (e.g. the canonical graph without its
    root, see :func:`motions_training.style_model.canonical_token_adjacency`).
    """
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise MotionsError(f"adjacency: expected a square (N, N) matrix, got shape {a.shape}")
    if not np.allclose(a, a.T):
        raise MotionsError("adjacency: matrix is not symmetric")
    if self_loops:
        a = a + np.eye(a.shape[0])
    d = a.sum(axis=1)
    dinv = np.where(d > 0, 1.0 / np.sqrt(np.maximum(d, 1e-12)), 0.0)
    return (dinv[:, None] * a * dinv[None, :]).astype(np.float32)


class GraphConv(nn.Module):
    """Graph convolutional layer ``τ' = Â τ W`` (paper Eq. 7; SAME-style topology prior).

    ``adjacency`` is the already normalised Â (N, N) float32, e.g. ``Skeleton.adjacency()``;
    it is a fixed (non-trained) buffer, so joint i's output mixes only the tokens of i and
    its graph neighbours. W is a ``Linear(dim, dim)`` (with bias).
    """

    def __init__(self, adjacency: np.ndarray, dim: int, bias: bool = True):
        super().__init__()
        adj = np.asarray(adjacency, dtype=np.float32)
        if adj.ndim != 2 or adj.shape[0] != adj.shape[1] or adj.shape[0] == 0:
            raise MotionsError(f"GraphConv: adjacency must be (N, N), got shape {adj.shape}")
        if not np.all(np.isfinite(adj)):
            raise MotionsError("GraphConv: adjacency has non-finite entries")
        self.register_buffer("adjacency", torch.from_numpy(adj.copy()))
        self.linear = nn.Linear(dim, dim, bias=bias)

    @property
    def num_nodes(self) -> int:
        return int(self.adjacency.shape[0])

    def forward(self, tau: torch.Tensor) -> torch.Tensor:
        """τ (..., N, C) → (..., N, C)."""
        return self.linear(self.adjacency @ tau)


class TopologyTokens(nn.Module):
    """Learnable topology-encoded tokens τ ∈ R^{N×C} (init N(0, 0.02)), refined by a GCL
    (paper §3.2, Eq. 7). ``use_gcl=False`` is the "no GCL" ablation: τ is returned as is."""

    def __init__(self, adjacency: np.ndarray, dim: int, use_gcl: bool = True):
        super().__init__()
        n = int(np.asarray(adjacency).shape[0])
        self.tokens = nn.Parameter(torch.randn(n, dim) * 0.02)
        self.use_gcl = bool(use_gcl)
        # The GCL is built either way (it holds Â, which documents the topology);
        # it is only applied when use_gcl is set.
        self.gcl = GraphConv(adjacency, dim)

    @property
    def num_tokens(self) -> int:
        return int(self.tokens.shape[0])

    def forward(self) -> torch.Tensor:
        """→ τ' (N, C)."""
        return self.gcl(self.tokens) if self.use_gcl else self.tokens


# ----------------------------------------------------------------------------- AdaIN


def adain(x: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, eps: float = 1e-5,
          padding_mask: torch.Tensor | None = None) -> torch.Tensor:
    """AdaIN (Huang & Belongie 2017) of canonical motion features with a style embedding.

    x (B, ..., C), e.g. f_xΩ (B, T, N, C); mu, sigma (B, C) — "the mean and standard
    deviation of motion features in the canonical motion space" (paper §3).
    Instance statistics are taken per sample and per channel over ALL middle axes (for
    (B, T, N, C): over frames and joint tokens together, T·N values), biased variance:
    ``x̂ = (x − mean) / sqrt(var + eps)``; returns ``x̂ · σ + μ`` (B, ..., C). So every
    channel of the output has mean μ_c and std ≈ σ_c over (T, N).
    ``padding_mask`` (B, T) bool, True = padded frame (axis 1 of x): padded frames are left
    out of the statistics (they are still transformed). A sample needs ≥ 1 valid frame.
    """
    if x.dim() < 3:
        raise MotionsError(f"adain: x must be (B, ..., C) with at least one middle axis, "
                           f"got shape {tuple(x.shape)}")
    axes = tuple(range(1, x.dim() - 1))
    if padding_mask is None:
        mean = x.mean(dim=axes, keepdim=True)
        centred = x - mean
        var = (centred * centred).mean(dim=axes, keepdim=True)
    else:
        w = (~padding_mask).to(x.dtype).reshape(padding_mask.shape + (1,) * (x.dim() - 2))
        count = (w.sum(dim=1, keepdim=True) * (x[0, 0].numel() // x.shape[-1])).clamp(min=1.0)
        count = count.reshape((x.shape[0],) + (1,) * (x.dim() - 1))
        mean = (x * w).sum(dim=axes, keepdim=True) / count
        centred = x - mean
        var = (centred * centred * w).sum(dim=axes, keepdim=True) / count
    x_hat = centred / torch.sqrt(var + eps)
    view = (x.shape[0],) + (1,) * len(axes) + (x.shape[-1],)
    return x_hat * sigma.reshape(view) + mu.reshape(view)


# ----------------------------------------------------------------------------- MLP parts


def gelu(x: torch.Tensor) -> torch.Tensor:
    """Exact GELU written with ``torch.erf`` (exports to Erf, not to the opset-20 Gelu).

    Written ``x · 0.5 · (1 + erf(x / √2))`` (Mul, Div, Erf, Add, Mul): the one order of
    these ops that ONNX Runtime's optimiser fuses into its single-kernel Gelu (checked on
    ORT 1.32; ``0.5 · x · (1 + erf(x · 1/√2))`` is left as five passes). The shipped graph
    keeps the ai.onnx ops; the fusion happens in the engine's session."""
    return x * 0.5 * (1.0 + torch.erf(x / math.sqrt(2.0)))


class FeedForward(nn.Module):
    """``Linear(C→hidden) → GELU → dropout → Linear(hidden→C) → dropout``; (..., C) → (..., C)."""

    def __init__(self, dim: int, hidden: int, dropout: float = 0.0):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.fc2(self.dropout(gelu(self.fc1(x)))))


class DropPath(nn.Module):
    """Stochastic depth: zero a whole residual branch per sample with probability ``p`` in
    training (scaling the kept ones by 1/(1−p)); identity in eval and export."""

    def __init__(self, p: float = 0.0):
        super().__init__()
        if not 0.0 <= p < 1.0:
            raise MotionsError(f"DropPath: p must be in [0, 1), got {p}")
        self.p = float(p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = 1.0 - self.p
        shape = (x.shape[0],) + (1,) * (x.dim() - 1)
        mask = torch.rand(shape, dtype=x.dtype, device=x.device) < keep
        return x * mask.to(x.dtype) / keep


# ----------------------------------------------------------------------------- attention


class MultiHeadAttention(nn.Module):
    """Multi-head scaled dot-product attention, written as matmul + softmax.

    forward(x (..., Lq, C), memory (..., Lk, kv_dim) or None for self-attention,
    bias broadcastable to (..., H, Lq, Lk) added to the logits (e.g. a relative position
    bias), key_padding_mask (..., Lk) bool, True = ignore that key) → (..., Lq, C).
    A query whose keys are all masked attends uniformly (finite mask value, never NaN).
    """

    def __init__(self, dim: int, heads: int, dropout: float = 0.0, kv_dim: int | None = None,
                 bias: bool = True):
        super().__init__()
        if dim % heads != 0:
            raise MotionsError(f"MultiHeadAttention: dim {dim} is not divisible by heads {heads}")
        kv_dim = dim if kv_dim is None else kv_dim
        self.dim, self.heads, self.head_dim = dim, heads, dim // heads
        self.scale = 1.0 / math.sqrt(self.head_dim)
        self.q_proj = nn.Linear(dim, dim, bias=bias)
        self.k_proj = nn.Linear(kv_dim, dim, bias=bias)
        self.v_proj = nn.Linear(kv_dim, dim, bias=bias)
        self.out_proj = nn.Linear(dim, dim, bias=bias)
        self.attn_dropout = nn.Dropout(dropout)
        self._masks: dict[int, torch.Tensor] = {}

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        # (..., L, C) -> (..., H, L, d)
        return x.reshape(x.shape[:-1] + (self.heads, self.head_dim)).transpose(-2, -3)

    def _head_mask(self, lk: int) -> torch.Tensor:
        """(H·Lk, C) float32: 1 where row h·Lk + j and channel c belong to the same head."""
        m = self._masks.get(lk)
        if m is None:
            rows = np.repeat(np.arange(self.heads), lk)                           # head of each row
            cols = np.arange(self.dim) // self.head_dim                           # head of each channel
            m = torch.from_numpy((rows[:, None] == cols[None, :]).astype(np.float32))
            self._masks[lk] = m
        return m

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None,
                bias: torch.Tensor | None = None,
                key_padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        kv = x if memory is None else memory
        lk = kv.shape[-2]
        if isinstance(lk, int) and lk * self.heads <= MERGED_HEADS_MAX_KEYS:
            return self._forward_merged(x, kv, lk, bias, key_padding_mask)
        q = self._split(self.q_proj(x)) * self.scale            # (..., H, Lq, d)
        k = self._split(self.k_proj(kv))                        # (..., H, Lk, d)
        v = self._split(self.v_proj(kv))                        # (..., H, Lk, d)
        logits = q @ k.transpose(-1, -2)                        # (..., H, Lq, Lk)
        if bias is not None:
            logits = logits + bias
        if key_padding_mask is not None:
            m = key_padding_mask.unsqueeze(-2).unsqueeze(-3)    # (..., 1, 1, Lk)
            logits = logits.masked_fill(m, _MASK_VALUE)
        attn = self.attn_dropout(torch.softmax(logits, dim=-1))
        out = (attn @ v).transpose(-2, -3)                      # (..., Lq, H, d)
        return self.out_proj(out.reshape(out.shape[:-2] + (self.dim,)))

    def _forward_merged(self, x: torch.Tensor, kv: torch.Tensor, lk: int, bias: torch.Tensor | None,
                        key_padding_mask: torch.Tensor | None) -> torch.Tensor:
        """The same attention with the heads kept in the channel axis (no per-head
        Transposes): the keys and values are laid out block-diagonally,
        ``Kb[h·Lk + j, c] = k[j, c]·[c ∈ head h]`` (H·Lk, C), so that ``q @ Kbᵀ`` is every
        head's logits side by side (..., Lq, H·Lk) and ``softmax_h(·) @ Vb`` lands in
        (..., Lq, C) with head h in its own channels. H times the FLOPs of the two
        products, for a static, small Lk (the joint tokens' keys). With very few keys
        (2·H·Lk ≤ C) the query and output projections are folded into the keys/values."""
        mask = self._head_mask(lk).to(device=x.device, dtype=x.dtype)       # (H·Lk, C)
        k, v = self.k_proj(kv), self.v_proj(kv)                             # (..., Lk, C)
        kb = torch.cat([k] * self.heads, dim=-2) * (mask * self.scale)      # (..., H·Lk, C)
        vb = torch.cat([v] * self.heads, dim=-2) * mask                     # (..., H·Lk, C)
        fold = 2 * self.heads * lk <= self.dim
        if fold:
            # Few keys (e.g. D's two, f_p and f_m[t]): fold the query and output projections
            # into them, once per key set instead of once per query token:
            # (x Wqᵀ + b_q) Kbᵀ = x (Wqᵀ Kbᵀ) + b_q Kbᵀ and (A Vb) Woᵀ = A (Vb Woᵀ).
            kbt = kb.transpose(-1, -2)                                      # (..., C, H·Lk)
            wq = self.q_proj.weight.t() @ kbt                               # (..., C_in, H·Lk)
            logits = x @ wq                                                 # (..., Lq, H·Lk)
            if self.q_proj.bias is not None:
                logits = logits + (self.q_proj.bias @ kbt).unsqueeze(-2)
            logits = logits.unflatten(-1, (self.heads, lk))                 # (..., Lq, H, Lk)
        else:
            q = self.q_proj(x)                                              # (..., Lq, C)
            logits = (q @ kb.transpose(-1, -2)).unflatten(-1, (self.heads, lk))  # (..., Lq, H, Lk)
        if bias is not None:  # broadcastable to (..., H, Lq, Lk): bring H next to Lk
            logits = logits + (bias.transpose(-2, -3) if bias.dim() >= 3 else bias.unsqueeze(-2))
        if key_padding_mask is not None:
            m = key_padding_mask.unsqueeze(-2).unsqueeze(-3)                # (..., 1, 1, Lk)
            logits = logits.masked_fill(m, _MASK_VALUE)
        attn = self.attn_dropout(torch.softmax(logits, dim=-1)).flatten(-2)  # (..., Lq, H·Lk)
        if fold:
            out = attn @ (vb @ self.out_proj.weight.t())                    # (..., Lq, C)
            return out if self.out_proj.bias is None else out + self.out_proj.bias
        return self.out_proj(attn @ vb)                                     # (..., Lq, C)


class TransformerEncoderLayer(nn.Module):
    """Pre-LN encoder layer: ``x += SA(LN(x)); x += FFN(LN(x))`` (each branch through
    dropout and optional stochastic depth). x (..., L, C) → (..., L, C)."""

    def __init__(self, dim: int, heads: int, ffn: int, dropout: float = 0.0,
                 drop_path: float = 0.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = MultiHeadAttention(dim, heads, dropout)
        self.norm2 = nn.LayerNorm(dim)
        self.ffn = FeedForward(dim, ffn, dropout)
        self.dropout = nn.Dropout(dropout)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor, bias: torch.Tensor | None = None,
                key_padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.drop_path(self.dropout(
            self.attn(self.norm1(x), bias=bias, key_padding_mask=key_padding_mask)))
        return x + self.drop_path(self.ffn(self.norm2(x)))


class TransformerDecoderLayer(nn.Module):
    """Pre-LN decoder layer over query tokens with cross-attention to a memory:
    ``x += SA(LN(x)); x += CA(LN(x), memory); x += FFN(LN(x))``.

    x (..., Lq, C) query tokens (e.g. the N joint tokens of a frame), memory (..., Lk, kv_dim)
    keys/values (not normalised here: normalise them upstream), optional self-attention
    bias / cross-attention ``memory_mask`` (..., Lk) bool, True = ignore. → (..., Lq, C).
    """

    def __init__(self, dim: int, heads: int, ffn: int, dropout: float = 0.0,
                 kv_dim: int | None = None, drop_path: float = 0.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.self_attn = MultiHeadAttention(dim, heads, dropout)
        self.norm2 = nn.LayerNorm(dim)
        self.cross_attn = MultiHeadAttention(dim, heads, dropout, kv_dim=kv_dim)
        self.norm3 = nn.LayerNorm(dim)
        self.ffn = FeedForward(dim, ffn, dropout)
        self.dropout = nn.Dropout(dropout)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor, memory: torch.Tensor,
                self_bias: torch.Tensor | None = None,
                memory_mask: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.drop_path(self.dropout(self.self_attn(self.norm1(x), bias=self_bias)))
        x = x + self.drop_path(self.dropout(
            self.cross_attn(self.norm2(x), memory, key_padding_mask=memory_mask)))
        return x + self.drop_path(self.ffn(self.norm3(x)))


# ----------------------------------------------------------------------------- embeddings


class SinusoidalPositionalEncoding(nn.Module):
    """Transformer sinusoid of a float position (frame index, time in frames, or a
    diffusion step): t (...) → (..., dim) = [sin(t·ω_k), cos(t·ω_k)], ω_k =
    max_period^(−k/(dim/2)), k = 0..dim/2−1. No table, so any length and any real t."""

    def __init__(self, dim: int, max_period: float = 10000.0):
        super().__init__()
        if dim % 2 != 0 or dim <= 0:
            raise MotionsError(f"SinusoidalPositionalEncoding: dim must be even, got {dim}")
        half = dim // 2
        freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32) / half)
        self.register_buffer("freqs", freqs, persistent=False)
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        arg = t.to(torch.float32).unsqueeze(-1) * self.freqs    # (..., dim/2)
        return torch.cat([torch.sin(arg), torch.cos(arg)], dim=-1)


class TimestepEmbedding(nn.Module):
    """Diffusion step embedding: s (B,) float → sinusoid(freq_dim) → Linear → SiLU → Linear
    → (B, dim). ``s`` is a float32 tensor (DESIGN §8: t travels as float32)."""

    def __init__(self, dim: int, freq_dim: int | None = None, max_period: float = 10000.0):
        super().__init__()
        freq_dim = dim if freq_dim is None else freq_dim
        self.sinusoid = SinusoidalPositionalEncoding(freq_dim, max_period)
        self.fc1 = nn.Linear(freq_dim, dim)
        self.fc2 = nn.Linear(dim, dim)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.silu(self.fc1(self.sinusoid(s))))


class AdaLN(nn.Module):
    """Adaptive LayerNorm: ``LN(x) · (1 + scale) + shift`` with (shift, scale) =
    Linear(SiLU(emb)) (DiT / SinMDM adaLN). The Linear is zero-initialised, so at init it is a
    plain (affine-free) LayerNorm. x (B, ..., C), emb (B, emb_dim) → (B, ..., C)."""

    def __init__(self, dim: int, emb_dim: int, eps: float = 1e-6):
        super().__init__()
        self.norm = nn.LayerNorm(dim, eps=eps, elementwise_affine=False)
        self.proj = nn.Linear(emb_dim, 2 * dim)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def modulation(self, emb: torch.Tensor, ndim: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(shift, scale), each (B, 1, ..., 1, C) for an x of rank ``ndim``."""
        shift, scale = self.proj(F.silu(emb)).chunk(2, dim=-1)
        view = (emb.shape[0],) + (1,) * (ndim - 2) + (shift.shape[-1],)
        return shift.reshape(view), scale.reshape(view)

    def forward(self, x: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
        shift, scale = self.modulation(emb, x.dim())
        return self.norm(x) * (1.0 + scale) + shift
