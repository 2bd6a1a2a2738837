"""SinMDM's QnA denoiser: the TSD diffusion encoder (paper §3.3, DESIGN §6).

QnA ("Learned Queries for Efficient Local Attention", Arar et al. 2022) as used by SinMDM
(Raab et al. 2023; in the SinMDM repository ``models/qna.py`` and ``models/mdm_qnanet.py``): in every layer ONE
learned query per head, shared over time, attends over the keys/values of a small local
window of frames around each output frame, with a learned relative position bias per
(head, offset). Frames outside the clip take no part (SinMDM zero-pads ``exp(score)``,
which is the same as masking them out of the softmax). Eight such blocks with 3-frame
windows see 1 + 8·2 = 17 frames: a narrow receptive field is what lets one clip be learned
without being memorised (SinMDM §3).

Block (SinMDM ``QnABlock2d``)::

    h = x + drop_path(QnA(adaLN_1(LN(x), e)))
    y = h + drop_path(FFN(adaLN_2(LN(h), e)))

where ``e`` is the timestep embedding of the diffusion step ``s`` and ``adaLN(z, e) =
z·(1 + scale(e)) + shift(e)`` with a zero-initialised projection. The stack ends with a
LayerNorm + adaLN + linear projection, giving the motion content feature
``f_x (B, T, C_out)`` (paper §3.3).

Export: the window gather is built from one ``Pad`` and ``2r+1`` slices of the padded
tensor (no Einsum, no ScatterND, no Unfold); the cost is linear in T.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from motions_runtime.errors import MotionsError
from motions_training.nets import AdaLN, DropPath, FeedForward, TimestepEmbedding

log = logging.getLogger(__name__)

#: score given to window positions outside the clip (exp() of it is exactly 0 in fp32)
_MASKED = -1.0e9


@dataclass(frozen=True)
class QnAConfig:
    """QnA diffusion encoder hyper-parameters.

    Attributes:
        in_dim: input channels D_char = N·6 + 3 of the noised character motion x_s.
        dim: width of the QnA blocks.
        out_dim: width of the output feature f_x (None = ``dim``); must be the style
            model's C when it feeds the canonical decoder.
        blocks: number of QnA blocks (SinMDM: 8).
        heads: attention heads per QnA layer (``dim % heads == 0``).
        window: frames each output frame attends to (odd; SinMDM uses 3 in DESIGN §6).
        ffn: hidden width of the per-frame feed-forward (SinMDM: 4·dim).
        drop_path: stochastic-depth rate of the LAST block; block i uses
            ``drop_path · i / (blocks - 1)`` (SinMDM's linear rule; its default is 0.5).
        dropout: dropout inside the feed-forward.
        time_dim: width of the timestep embedding e (None = 4·dim, as SinMDM).
    """

    in_dim: int
    dim: int = 128
    out_dim: int | None = None
    blocks: int = 8
    heads: int = 4
    window: int = 3
    ffn: int | None = None
    drop_path: float = 0.5
    dropout: float = 0.0
    time_dim: int | None = None

    def __post_init__(self) -> None:
        if self.in_dim <= 0 or self.dim <= 0 or self.blocks <= 0 or self.heads <= 0:
            raise MotionsError(f"QnAConfig sizes must be positive: {self}")
        if self.dim % self.heads:
            raise MotionsError(f"QnAConfig.dim={self.dim} must be divisible by heads={self.heads}")
        if self.window < 1 or self.window % 2 == 0:
            raise MotionsError(f"QnAConfig.window must be a positive odd number, got {self.window}")
        if not 0.0 <= self.drop_path < 1.0:
            raise MotionsError(f"QnAConfig.drop_path must be in [0, 1), got {self.drop_path}")

    @property
    def c_out(self) -> int:
        return self.dim if self.out_dim is None else self.out_dim

    @property
    def c_ffn(self) -> int:
        return 4 * self.dim if self.ffn is None else self.ffn

    @property
    def c_time(self) -> int:
        return 4 * self.dim if self.time_dim is None else self.time_dim

    @property
    def receptive_field(self) -> int:
        """Frames of x_s that can influence one output frame: 1 + blocks·(window - 1)."""
        return 1 + self.blocks * (self.window - 1)


# ---------------------------------------------------------------------------- pieces
def shifted_windows(x: torch.Tensor, window: int, pad_value: float) -> list[torch.Tensor]:
    """Local temporal windows as ``window`` shifted copies of x.

    x (B, T, ...) -> list of ``window`` tensors (B, T, ...); entry o holds x[:, t + o - r]
    (r = window // 2) and ``pad_value`` where t + o - r is outside [0, T). One Pad plus
    slices: exportable, linear in T.
    """
    r = window // 2
    if r == 0:
        return [x]
    t = x.shape[1]
    # pad the time axis (dim 1) by r on both sides; F.pad lists dims from the last one
    pad = [0, 0] * (x.dim() - 2) + [r, r]
    xp = F.pad(x, pad, value=pad_value)  # (B, T + 2r, ...)
    return [xp[:, o : o + t] for o in range(window)]


# ---------------------------------------------------------------------------- QnA layer
class QnALayer(nn.Module):
    """Local attention with one learned query per head (Arar et al. 2022, SinMDM).

    For output frame t and head h::

        k_t = x_t W_k + b_k,  v_t = x_t W_v + b_v               (B, T, H, Dh)
        q_h = query_h / (‖query_h‖ · sqrt(Dh))                  learned, shared over t
        a_{t,o,h} = softmax_o( q_h · k_{t+o,h} + rpe[h, o] )    o ∈ [-r, r], in-clip only
        y_t = W_o concat_h( Σ_o a_{t,o,h} v_{t+o,h} ) + b_o

    The query is folded into the key projection (q·(W_k x + b) = x·(W_k q) + b·q) so the
    scores cost C_in·H per frame instead of C_in·C, as in SinMDM's fused QnA.
    """

    def __init__(self, in_dim: int, dim: int, heads: int, window: int, out_dim: int | None = None):
        super().__init__()
        if dim % heads:
            raise MotionsError(f"QnALayer dim={dim} must be divisible by heads={heads}")
        if window < 1 or window % 2 == 0:
            raise MotionsError(f"QnALayer window must be a positive odd number, got {window}")
        self.in_dim, self.dim, self.heads, self.window = in_dim, dim, heads, window
        self.head_dim = dim // heads
        std = math.sqrt(1.0 / self.head_dim)
        self.query = nn.Parameter(torch.randn(heads, self.head_dim) * std)  # (H, Dh)
        self.w_k = nn.Parameter(torch.randn(in_dim, heads, self.head_dim) * std)  # (C_in, H, Dh)
        self.b_k = nn.Parameter(torch.zeros(heads, self.head_dim))  # (H, Dh)
        self.rpe = nn.Parameter(torch.zeros(heads, window))  # relative position bias (H, W)
        self.to_v = nn.Linear(in_dim, dim)
        self.to_out = nn.Linear(dim, dim if out_dim is None else out_dim)

    def scaled_query(self) -> torch.Tensor:
        """q_h / (‖q_h‖ · sqrt(Dh)), (H, Dh) (SinMDM FusedQnA1d: normalise, then scale)."""
        q = self.query / (torch.linalg.vector_norm(self.query, dim=-1, keepdim=True) + 1e-6)
        return q / math.sqrt(self.head_dim)

    def scores(self, x: torch.Tensor) -> torch.Tensor:
        """q·k per frame and head: x (B, T, C_in) -> (B, T, H)."""
        q = self.scaled_query()  # (H, Dh)
        qwk = (self.w_k * q[None]).sum(-1)  # (C_in, H)
        qb = (self.b_k * q).sum(-1)  # (H,)
        return torch.matmul(x, qwk) + qb  # (B, T, H)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, C_in) -> (B, T, out_dim)."""
        b, t, _ = x.shape
        sc = shifted_windows(self.scores(x), self.window, _MASKED)  # W × (B, T, H)
        logits = torch.stack(sc, dim=-1) + self.rpe  # (B, T, H, W): softmax over the last axis
        attn = torch.softmax(logits, dim=-1).unsqueeze(-1)  # (B, T, H, W, 1)
        v = self.to_v(x).reshape(b, t, self.heads, self.head_dim)  # (B, T, H, Dh)
        vs = shifted_windows(v, self.window, 0.0)  # W × (B, T, H, Dh)
        y = attn[:, :, :, 0] * vs[0]
        for o in range(1, self.window):
            y = y + attn[:, :, :, o] * vs[o]  # (B, T, H, Dh)
        return self.to_out(y.reshape(b, t, self.dim))


class QnABlock(nn.Module):
    """[adaLN → QnA → drop-path residual; adaLN → FFN → drop-path residual] (SinMDM
    ``QnABlock2d``; adaLN = LayerNorm then shift/scale from the step embedding e)."""

    def __init__(self, dim: int, heads: int, window: int, ffn: int, time_dim: int,
                 drop_path: float = 0.0, dropout: float = 0.0):
        super().__init__()
        self.norm1 = AdaLN(dim, time_dim)
        self.attn = QnALayer(dim, dim, heads, window)
        self.norm2 = AdaLN(dim, time_dim)
        self.ffn = FeedForward(dim, ffn, dropout)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """x (B, T, dim), e (B, time_dim) -> (B, T, dim)."""
        x = x + self.drop_path(self.attn(self.norm1(x, e)))
        return x + self.drop_path(self.ffn(self.norm2(x, e)))


class QnADenoiserEncoder(nn.Module):
    """The TSD diffusion encoder: (x_s (B, T, D_char), s (B,) float) -> f_x (B, T, C_out).

    Input projection, timestep embedding e(s), ``blocks`` QnA blocks with adaLN from e and
    stochastic depth, then LN + adaLN + linear to C_out (paper §3.3 "the QnA-based
    diffusion encoder takes the noised motion x_s and the step s ... producing f_x").
    """

    def __init__(self, config: QnAConfig):
        super().__init__()
        self.config = cfg = config
        self.in_proj = nn.Linear(cfg.in_dim, cfg.dim)
        self.time = TimestepEmbedding(cfg.c_time, freq_dim=cfg.dim)
        rates = [cfg.drop_path * i / max(cfg.blocks - 1, 1) for i in range(cfg.blocks)]
        self.blocks = nn.ModuleList(
            QnABlock(cfg.dim, cfg.heads, cfg.window, cfg.c_ffn, cfg.c_time, p, cfg.dropout) for p in rates
        )
        self.out_norm = AdaLN(cfg.dim, cfg.c_time)
        self.out_proj = nn.Linear(cfg.dim, cfg.c_out)

    def forward(self, x_s: torch.Tensor, s: torch.Tensor, cond: torch.Tensor | None = None) -> torch.Tensor:
        """x_s (B, T, in_dim) noised motion features, s (B,) float diffusion step, cond
        (B, c_time) an optional condition embedding added to the step embedding (as MDM adds
        its condition to the step token) -> f_x (B, T, c_out)."""
        e = self.time(s)  # (B, c_time)
        if cond is not None:
            e = e + cond
        h = self.in_proj(x_s)  # (B, T, dim)
        for blk in self.blocks:
            h = blk(h, e)
        return self.out_proj(self.out_norm(h, e))  # (B, T, c_out)
