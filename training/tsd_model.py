"""The topology-shifted stylization diffusion (TSD) model of one character (paper §3.2–3.3,
Eq. 2, 7–11; DESIGN §6–7).

    x_s (B, T, N·6+3), s (B,) ─► QnA diffusion encoder ─► f_x (B, T, C)
                                  [stride k: f_x low-passed and subsampled to T' = ⌈T/k⌉]
    f_p (B, C) ─┐                                 │
                └──► frozen canonical decoder D(f_p, f_x) ─► f_Ω (B, T', NΩ, C)
                       content branch: f_Ω ─────────────────────────┐
                       stylised branch: AdaIN(f_Ω; μ, σ) ───────────┤   (inference: blend α)
                                                                    ▼
         diffusion decoder: per frame, N joint queries GCL(τΦ) + time code attend to that
         frame's NΩ canonical tokens → per-joint linear heads (C → 6) → (B, T', N·6)
                                  [stride k: linear upsampling back to T]
    x_s, s ─► root net (independent 3-layer 1-D conv) ─► (vx, vz, y) (B, T, 3)
    x̂0 = [joint channels, root channels] in the FeatureLayout order (B, T, N·6+3)

The network predicts x0 (SinMDM / DESIGN §7). Training (Eq. 11) optimises τΦ, the QnA
encoder, the diffusion decoder and the root net; D (with τΩ) is frozen: its parameters have
``requires_grad=False`` and it stays in eval mode whatever ``train()`` is called with, but
gradients flow *through* it to the encoder.

Ablations (DESIGN §6):
- ``use_tet=False`` ("no TET", QnA everywhere, joint dim 1): no joint tokens for the
  character. Per frame the NΩ canonical tokens are flattened (NΩ·C) and mapped by
  Linear → GELU → Linear straight to the N·6 rotation channels, so the character side of
  the model only ever holds one vector per frame.
- ``use_gcl=False``: τΦ is used as the decoder queries without the GCL refinement (Eq. 7).
- ``clip_style=True`` (MotionCLIP-style, no f_p concatenation): the keys/values of D get
  **zeros** in place of f_p, so style reaches the character only through AdaIN (μ, σ). With a
  D pre-trained without a style key (``CanonicalDecoderConfig.use_style_key=False``) D
  ignores f_p anyway and the zeros are a no-op; with a D that has one, the zero key is what
  "no f_p" means for a frozen network (a warning is logged, since D never saw it in
  training).

Temporal stride (``joint_stride`` k, the cost lever of DESIGN §6): the joint-token stage
(D and the diffusion decoder, ≈ T·(NΩ+N)·layers·14·C² multiply-adds) runs on every k-th
frame of a triangle-low-passed f_x; its per-joint rotation channels are brought back to T
frames by linear interpolation. The QnA encoder and the root net always run at full rate.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from motions_runtime.canonical import N_OMEGA
from motions_runtime.errors import MotionsError
from motions_runtime.features import FeatureLayout
from motions_runtime.skeleton import Skeleton
from motions_training.nets import (
    FeedForward,
    MultiHeadAttention,
    SinusoidalPositionalEncoding,
    TimestepEmbedding,
    TopologyTokens,
    TransformerDecoderLayer,
    adain,
    gelu,
)
from motions_training.qna import QnAConfig, QnADenoiserEncoder
from motions_training.style_model import CanonicalDecoder, StyleModel

log = logging.getLogger(__name__)

__all__ = [
    "DENOISER_INPUTS",
    "DENOISER_OUTPUTS",
    "TSD_PRESETS",
    "DenoiseGraph",
    "TSDConfig",
    "TSDModel",
    "TSDOutput",
    "measure_denoise_cost",
    "tsd_config",
]

#: input / output names of the exported ``denoiser.onnx`` (DESIGN §8)
DENOISER_INPUTS = ("x_s", "s", "f_p", "mu", "sigma", "alpha")
DENOISER_OUTPUTS = ("x0",)


# ----------------------------------------------------------------------------- config


@dataclass(frozen=True)
class TSDConfig:
    """Hyper-parameters of one character's TSD model.

    Attributes:
        char_dim: feature channels per frame, N·6 + 3 (checked).
        num_joints: N, joints of the character's skeleton.
        dim: C, the width of the canonical space: the style model's C
            (``tsd_config(canonical_dim=...)``; ``TSDModel`` checks it).
        qna: the diffusion encoder (``qna.in_dim == char_dim``, ``qna.c_out == dim``).
        dec_layers, heads, ffn, dropout: the diffusion decoder (mirror of D).
        use_tet, use_gcl, clip_style: ablation switches (module docstring).
        relative_adain: stylise with AdaIN *relative to the prompt bank's mean style*
            (``_stylise``; our deviation from the paper's plain AdaIN, see there). False =
            the paper's ``AdaIN(f_Ω; μ, σ)``.
        root_conv_layers, root_hidden, root_kernel: the independent root-translation conv
            net (paper §4.1: "an independent three-layer convolutional network").
        joint_stride: k ≥ 1, temporal stride of the joint-token stage (1 = full rate).
        time_code: add a (learned projection of a) sinusoidal frame code to the joint
            queries, as D does.
        dec_self_attention: decoder layers with self-attention over the N joint tokens
            (True, a mirror of D) or cross-attention + FFN only (False: the paper's
            "cross-attention block" of §3.2, about half the cost per layer).
        style_cond: also condition the QnA encoder and the root net on the style: an MLP
            of (f_p, μ, σ), scaled by α, is added to their step embeddings (ours, 2026-12-17:
            with the style only after the encoder, the stylised branch could change
            postures but not the tempo or the root's travel of a style). False = the
            paper's TSD, where the style enters only through D's f_p key and AdaIN.
        absolute_time: D's queries carry the absolute frame position (as in stage 1).
            False gives D every frame the code of frame 0 (use with ``time_code=False``):
            with crops nearly as long as the clip, absolute positions let the model tie
            the clip's phase to the frame index, and two seeds then give nearly the same
            clip (docs/training.md, "Why α = 1 was static").
        translated: joints whose animated translation is a feature (``FeatureLayout``);
            the root net predicts their 3·K channels after (vx, vz, y).
        detail_head: add a full-rate linear head on the QnA encoder's features f_x
            (C → N·6, zero at init) to the joint channels of both branches: the detail
            the joint-token stage's stride ``joint_stride`` cannot carry (a
            longer stride, a cheaper step).
    """

    char_dim: int
    num_joints: int
    dim: int
    qna: QnAConfig
    dec_layers: int = 2
    heads: int = 4
    ffn: int = 128
    dropout: float = 0.0
    use_tet: bool = True
    use_gcl: bool = True
    clip_style: bool = False
    relative_adain: bool = True
    root_conv_layers: int = 3
    root_hidden: int = 64
    root_kernel: int = 3
    joint_stride: int = 1
    time_code: bool = True
    dec_self_attention: bool = True
    style_cond: bool = False
    absolute_time: bool = True
    translated: tuple[int, ...] = ()
    detail_head: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.qna, dict):
            object.__setattr__(self, "qna", QnAConfig(**self.qna))
        object.__setattr__(self, "translated", tuple(self.translated))
        layout = self.layout
        if self.char_dim != layout.dim:
            raise MotionsError(f"TSDConfig: char_dim {self.char_dim} != num_joints·6 + 3 + 3·len(translated) "
                               f"= {layout.dim}")
        if self.qna.in_dim != self.char_dim:
            raise MotionsError(f"TSDConfig: qna.in_dim {self.qna.in_dim} != char_dim {self.char_dim}")
        if self.qna.c_out != self.dim:
            raise MotionsError(f"TSDConfig: qna output width {self.qna.c_out} != dim {self.dim}")
        if self.dim <= 0 or self.heads <= 0 or self.dim % self.heads or self.dim % 2:
            raise MotionsError(f"TSDConfig: dim {self.dim} must be even and divisible by heads {self.heads}")
        if self.dec_layers < 1 or self.ffn < 1 or self.root_hidden < 1:
            raise MotionsError("TSDConfig: dec_layers, ffn and root_hidden must be >= 1")
        if self.root_conv_layers < 1 or self.root_kernel < 1 or self.root_kernel % 2 == 0:
            raise MotionsError("TSDConfig: root_conv_layers >= 1 and an odd root_kernel are required")
        if self.joint_stride < 1:
            raise MotionsError(f"TSDConfig: joint_stride must be >= 1, got {self.joint_stride}")
        if not 0.0 <= self.dropout < 1.0:
            raise MotionsError(f"TSDConfig: dropout must be in [0, 1), got {self.dropout}")

    @property
    def layout(self) -> FeatureLayout:
        return FeatureLayout(self.num_joints, translated=self.translated)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TSDConfig:
        if not isinstance(d, dict):
            raise MotionsError(f"TSDConfig: expected a dict, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise MotionsError(f"TSDConfig: unknown field(s) {unknown}")
        d = dict(d)
        q = d.get("qna")
        if isinstance(q, dict):
            qnames = {f.name for f in dataclasses.fields(QnAConfig)}
            if set(q) - qnames:
                raise MotionsError(f"TSDConfig.qna: unknown field(s) {sorted(set(q) - qnames)}")
            d["qna"] = QnAConfig(**q)
        try:
            return cls(**d)
        except TypeError as e:
            raise MotionsError(f"TSDConfig: {e}") from None


#: per-preset sizes; ``dim`` (C) is the fallback when no style model gives it
#: (``tsd_config(canonical_dim=...)``) and equals ``style_model.CONFIGS[name].decoder.dim``
TSD_PRESETS: dict[str, dict[str, Any]] = {
    # As published: C = 512; SinMDM's QnA with 8 blocks, 4 heads, 3-frame windows.
    "paper": dict(dim=512, qna=dict(dim=512, blocks=8, heads=4, window=3, ffn=1024, drop_path=0.5, time_dim=512),
                  dec_layers=4, heads=8, ffn=1024, dropout=0.1, root_hidden=128, joint_stride=1),
    # 2 CPU cores (2026-12-17, commit 017658d): the joint-token stage (D and the diffusion decoder)
    # runs at every 6th frame with one cross-attention decoder layer, and a full-rate linear
    # head on the QnA features carries the detail that stride cannot; 4 QnA blocks. One step
    # is ×1.12-1.16 the speed of the SinMDM-sized reference at 240 frames by wall time,
    # ×1.20-1.25 by CPU time, over four runs, since the decoders' frame-independent queries
    # are computed once (2026-12-18; ×0.93-1.08 before; it was ×0.37-0.47 as "cpu-s2"),
    # 3000 steps take 4-5 CPU minutes instead of 9-11, and the probe's figures hold; the
    # default run is 6000 steps in the old budget (docs/training.md, "A cheaper layout";
    # docs/performance.md, "A cheaper step", "Queries computed once").
    "cpu": dict(dim=64, qna=dict(dim=64, blocks=4, heads=4, window=3, ffn=128, drop_path=0.5, time_dim=128),
                dec_layers=1, heads=4, ffn=96, dropout=0.0, root_hidden=64, joint_stride=6,
                dec_self_attention=False, detail_head=True),
    # The layout of the bundles before 2026-12-17 22:52 UTC (017658d): 1.10 GFLOP per step of a 240-frame, 37-joint
    # clip (measure_denoise_cost: QnA 0.11, D 0.45, diffusion decoder + heads + root net 0.54);
    # at full rate D alone costs 0.90 and the step 2.06 (2.81 with self-attention), hence the
    # stride 2 and the cross-attention-only decoder layers (paper §3.2).
    "cpu-s2": dict(dim=64, qna=dict(dim=64, blocks=8, heads=4, window=3, ffn=128, drop_path=0.5, time_dim=128),
                   dec_layers=2, heads=4, ffn=96, dropout=0.0, root_hidden=64, joint_stride=2,
                   dec_self_attention=False),
    # CI smoke tests only.
    "tiny": dict(dim=16, qna=dict(dim=16, blocks=8, heads=2, window=3, ffn=32, drop_path=0.1),
                 dec_layers=1, heads=2, ffn=32, dropout=0.0, root_hidden=16, joint_stride=1),
}


def tsd_config(preset: str, num_joints: int, *, canonical_dim: int | None = None, **overrides: Any) -> TSDConfig:
    """The ``preset`` ("paper", "cpu", "tiny") TSD config for an N-joint character.

    ``canonical_dim``: C, the width of the canonical space, taken from the style model
    the TSD model is built on (``StyleModel.config.dim``; the decoder D is shared, so the
    widths must be equal); None keeps the preset's ``dim`` (which matches the style model
    preset of the same name). ``overrides`` replace top-level fields (e.g.
    ``use_tet=False``); a ``qna`` override is a dict merged into the preset's QnA sizes.
    """
    if preset not in TSD_PRESETS:
        raise MotionsError(f"unknown TSD preset {preset!r}; presets are {sorted(TSD_PRESETS)}")
    kw = dict(TSD_PRESETS[preset])
    q = dict(kw.pop("qna"))
    q.update(overrides.pop("qna", {}) or {})
    kw.update(overrides)
    if canonical_dim is not None:
        kw["dim"] = int(canonical_dim)
    char_dim = FeatureLayout(num_joints, translated=kw.get("translated", ())).dim
    qna = QnAConfig(in_dim=char_dim, out_dim=kw["dim"], **q)
    return TSDConfig(char_dim=char_dim, num_joints=num_joints, qna=qna, **kw)


# ----------------------------------------------------------------------------- stride


def temporal_downsample(x: torch.Tensor, k: int) -> torch.Tensor:
    """Triangle low-pass then keep every k-th frame: (B, T, ...) → (B, ⌈T/k⌉, ...).

    Weights (k − |d|)/k² for |d| < k, replicate padding at the clip ends; coarse frame i
    sits at fine frame k·i. k = 1 returns x. Exports to Concat + Slice (no pooling op).
    """
    if k == 1:
        return x
    r = k - 1
    t = x.shape[1]
    xp = torch.cat([x[:, :1]] * r + [x] + [x[:, -1:]] * r, dim=1)   # (B, T + 2r, ...)
    y = xp[:, r:r + t] * (k / (k * k))
    for d in range(1, k):
        w = (k - d) / (k * k)
        y = y + w * (xp[:, r - d:r - d + t] + xp[:, r + d:r + d + t])
    return y[:, ::k]


def temporal_upsample(c: torch.Tensor, k: int, t: int | torch.SymInt) -> torch.Tensor:
    """Linear interpolation of coarse frames at k·i back to t fine frames:
    (B, T', ...) → (B, t, ...), with t ≤ k·T' (the last coarse frame is held). Built
    from Gather with computed indices, so the exported graph has no shape guards."""
    if k == 1:
        return c
    held = torch.cat([c, c[:, -1:]], dim=1)                         # (B, T'+1, ...) last held
    fine = torch.arange(t, device=c.device)                         # (t,)
    idx = torch.div(fine, k, rounding_mode="floor")                 # coarse frame ⌊f/k⌋
    frac = ((fine - idx * k).to(c.dtype) / k).reshape((1, -1) + (1,) * (c.dim() - 2))
    lo, hi = held.index_select(1, idx), held.index_select(1, idx + 1)   # (B, t, ...) Gather
    return lo + frac * (hi - lo)


# ----------------------------------------------------------------------------- modules


class JointHeads(nn.Module):
    """One linear map per joint, C → 6: (B, T, N, C) → (B, T, N·6)."""

    def __init__(self, num_joints: int, dim: int, out: int = 6):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(num_joints, dim, out) / np.sqrt(dim))  # (N, C, 6)
        self.bias = nn.Parameter(torch.zeros(num_joints, out))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        # one (T × C) @ (C × 6) product per joint and sample, not T·N products of one row
        y = torch.matmul(h.transpose(-2, -3), self.weight)                      # (B, N, T, 6)
        return (y.transpose(-2, -3) + self.bias).flatten(-2)                    # (B, T, N·6)


class CrossAttentionLayer(nn.Module):
    """Pre-LN ``x += CA(LN(x), memory); x += FFN(LN(x))`` (no self-attention among the
    queries): x (..., Lq, C), memory (..., Lk, C) → (..., Lq, C)."""

    def __init__(self, dim: int, heads: int, ffn: int, dropout: float = 0.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.cross_attn = MultiHeadAttention(dim, heads, dropout)
        self.norm2 = nn.LayerNorm(dim)
        self.ffn = FeedForward(dim, ffn, dropout)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        x = x + self.dropout(self.cross_attn(self.norm1(x), memory))
        return x + self.ffn(self.norm2(x))


class DiffusionDecoder(nn.Module):
    """Shifts canonical features to the character's space (paper §3.2, Fig. 4 right).

    Per frame t: queries GCL(τΦ) (N, C) + time code, keys/values the NΩ canonical tokens
    f[t] (NΩ, C); ``dec_layers`` pre-LN transformer decoder layers (self-attention over the
    N joints if ``dec_self_attention``, cross-attention to the NΩ tokens, FFN); LayerNorm;
    per-joint heads.
    forward(f (B, T', NΩ, C), pos (T',) float frame positions) → (B, T', N·6).
    """

    def __init__(self, config: TSDConfig, adjacency: np.ndarray):
        super().__init__()
        c = config
        self.tet = TopologyTokens(adjacency, c.dim, use_gcl=c.use_gcl)       # τΦ
        self.time_code = SinusoidalPositionalEncoding(c.dim) if c.time_code else None
        self.time_proj = nn.Linear(c.dim, c.dim) if c.time_code else None
        if self.time_proj is not None:
            nn.init.normal_(self.time_proj.weight, std=0.02)
            nn.init.zeros_(self.time_proj.bias)
        layer = TransformerDecoderLayer if c.dec_self_attention else CrossAttentionLayer
        self.layers = nn.ModuleList(layer(c.dim, c.heads, c.ffn, c.dropout) for _ in range(c.dec_layers))
        self.norm = nn.LayerNorm(c.dim)
        self.heads = JointHeads(c.num_joints, c.dim)

    def forward(self, f: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        b, t = f.shape[0], f.shape[1]
        q = self.tet().unsqueeze(0)                                         # (1, N, C)
        if self.time_code is not None:
            q = q + self.time_proj(self.time_code(pos)).unsqueeze(1)        # (T', N, C)
        h = q.unsqueeze(0)                                                  # (1, T' or 1, N, C)
        if self.training:  # per-(sample, frame) dropout masks, as CanonicalDecoder.forward
            h = h.expand(b, t, -1, -1)                                      # (B, T', N, C)
        for layer in self.layers:
            h = layer(h, f)
        return self.heads(self.norm(h))                                     # (B, T', N·6)


class FlatDecoder(nn.Module):
    """"No TET" ablation (joint dim 1): per frame Linear(NΩ·C → C) → GELU → Linear(C → N·6)
    of the flattened canonical tokens. forward(f (B, T', NΩ, C), pos ignored) → (B, T', N·6)."""

    def __init__(self, config: TSDConfig):
        super().__init__()
        self.fc1 = nn.Linear(N_OMEGA * config.dim, config.dim)
        self.fc2 = nn.Linear(config.dim, config.num_joints * 6)

    def forward(self, f: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        return self.fc2(gelu(self.fc1(f.flatten(-2))))


class RootConvNet(nn.Module):
    """Independent root-translation net (paper §4.1): ``layers`` 1-D convolutions over time
    (kernel k, zero 'same' padding, SiLU between), the step embedding added after the
    first. forward(x_s (B, T, D_char), s (B,)) → (vx, vz, y) (B, T, 3). Receptive field
    1 + layers·(k − 1) frames."""

    def __init__(self, in_dim: int, hidden: int, layers: int = 3, kernel: int = 3, out: int = 3):
        super().__init__()
        self.time = TimestepEmbedding(hidden)
        dims = [in_dim] + [hidden] * (layers - 1) + [out]
        self.convs = nn.ModuleList(
            nn.Conv1d(dims[i], dims[i + 1], kernel, padding=kernel // 2) for i in range(layers))

    def forward(self, x_s: torch.Tensor, s: torch.Tensor, cond: torch.Tensor | None = None) -> torch.Tensor:
        """cond (B, hidden): an optional condition embedding added to the step embedding."""
        h = x_s.transpose(1, 2)                                             # (B, D, T)
        for i, conv in enumerate(self.convs):
            h = conv(h)
            if i == 0 and len(self.convs) > 1:
                e = self.time(s) if cond is None else self.time(s) + cond
                h = h + e.unsqueeze(-1)                                     # (B, hidden, T)
            if i < len(self.convs) - 1:
                h = F.silu(h)
        return h.transpose(1, 2)                                            # (B, T, 3)


class TSDOutput(NamedTuple):
    x0_content: torch.Tensor       # (B, T, N·6+3) x̂0, content branch (Eq. 8)
    x0_styled: torch.Tensor        # (B, T, N·6+3) x̂0ᵖ, stylised branch (Eq. 9)
    f_omega_styled: torch.Tensor   # (B, T, NΩ, C) AdaIN(f_Ω; μ, σ), for Eq. 10 (at T frames)


class TSDModel(nn.Module):
    """One character's TSD model (paper §3.3, Fig. 4).

    Args:
        config: :class:`TSDConfig`.
        adjacency: the character's Â (N, N), ``Skeleton.adjacency()`` (paper Eq. 7).
        canonical_decoder: the pre-trained D (``StyleModel.decoder``); it is frozen here
            (``requires_grad=False``, always eval) and registered as ``self.canonical`` so
            that :meth:`denoise` exports as one graph.
    """

    def __init__(self, config: TSDConfig, adjacency: np.ndarray, canonical_decoder: CanonicalDecoder):
        super().__init__()
        c = config
        adj = np.asarray(adjacency, dtype=np.float32)
        if adj.shape != (c.num_joints, c.num_joints):
            raise MotionsError(f"TSDModel: adjacency must be ({c.num_joints}, {c.num_joints}), got {adj.shape}")
        if not isinstance(canonical_decoder, CanonicalDecoder):
            raise MotionsError(f"TSDModel: canonical_decoder must be a CanonicalDecoder, got "
                               f"{type(canonical_decoder).__name__}")
        if canonical_decoder.config.dim != c.dim:
            raise MotionsError(f"TSDModel: config.dim {c.dim} != canonical decoder dim "
                               f"{canonical_decoder.config.dim} (the style model's C)")
        if c.clip_style and canonical_decoder.config.use_style_key:
            log.warning("clip_style: the canonical decoder was trained with an f_p key; it gets zeros there")
        self.config = c
        self.layout = c.layout
        self.encoder = QnADenoiserEncoder(c.qna)
        self.canonical = canonical_decoder
        for p in self.canonical.parameters():
            p.requires_grad_(False)
        self.canonical.eval()
        self.decoder: nn.Module = DiffusionDecoder(c, adj) if c.use_tet else FlatDecoder(c)
        self.root_net = RootConvNet(c.char_dim, c.root_hidden, c.root_conv_layers, c.root_kernel,
                                    out=c.layout.root_net_dim)              # root + joint translations
        if c.style_cond:
            e_dim = c.qna.c_time
            self.style_embed = nn.Sequential(nn.Linear(3 * c.dim, e_dim), nn.SiLU(), nn.Linear(e_dim, e_dim))
            self.style_root = nn.Linear(e_dim, c.root_hidden)
            for lin in (self.style_embed[2], self.style_root):       # zero at init: starts as the paper's TSD
                nn.init.zeros_(lin.weight)
                nn.init.zeros_(lin.bias)
        if c.detail_head:
            self.detail = nn.Linear(c.dim, c.num_joints * 6)
            nn.init.zeros_(self.detail.weight)
            nn.init.zeros_(self.detail.bias)
        # the reference style statistics for relative AdaIN (set from the prompt bank)
        self.register_buffer("style_mu_ref", torch.zeros(c.dim))
        self.register_buffer("style_sigma_ref", torch.ones(c.dim))

    def set_style_reference(self, mu: np.ndarray, sigma: np.ndarray) -> None:
        """The mean style statistics (C,) of the prompt bank, for relative AdaIN."""
        self.style_mu_ref.copy_(torch.as_tensor(np.asarray(mu, np.float32)))
        self.style_sigma_ref.copy_(torch.as_tensor(np.asarray(sigma, np.float32)))

    def _stylise(self, f: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
        """Stylise canonical features f (B, T', NΩ, C) with the prompt's (μ, σ) (B, C).

        Paper (Eq. 2, §3.3): AdaIN(f; μ, σ) = (f − m_f) / s_f · σ + μ, with m_f, s_f the
        instance statistics of f over (T', NΩ). We found that the diffusion decoder, trained
        on the content branch's f_Ω, collapses to a near-static, seed-independent pose on
        those inputs: μ, σ of E live in stage 1's statistics, far from the character's f_Ω
        (docs/training.md). ``relative_adain`` (default) applies the prompt's statistics
        *relative to the prompt bank's mean style* (μ̄, σ̄):

            f' = (f − m_f) · σ / σ̄ + m_f + (μ − μ̄)

        which is the identity for the average style and AdaIN's change of statistics for
        any other, so the decoder's input stays near what it was trained on."""
        if not self.config.relative_adain:
            return adain(f, mu, sigma)
        dims = tuple(range(1, f.dim() - 1))
        m = f.mean(dim=dims, keepdim=True)
        shape = (f.shape[0],) + (1,) * (f.dim() - 2) + (f.shape[-1],)
        scale = (sigma / self.style_sigma_ref).reshape(shape)
        shift = (mu - self.style_mu_ref).reshape(shape)
        return (f - m) * scale + m + shift

    @classmethod
    def for_skeleton(cls, skeleton: Skeleton, style_model: StyleModel, preset: str = "cpu",
                     **overrides: Any) -> TSDModel:
        """A fresh model for ``skeleton`` on top of ``style_model``'s D (preset sizes)."""
        cfg = tsd_config(preset, skeleton.num_joints, **overrides)
        return cls(cfg, skeleton.adjacency(), style_model.decoder)

    # ------------------------------------------------------------------ bookkeeping
    @property
    def tau_phi(self) -> TopologyTokens | None:
        """The character's TET τΦ (None in the no-TET ablation)."""
        return self.decoder.tet if isinstance(self.decoder, DiffusionDecoder) else None

    def train(self, mode: bool = True) -> TSDModel:
        super().train(mode)
        self.canonical.eval()          # D is frozen: no dropout, ever
        return self

    def trainable_parameters(self) -> list[nn.Parameter]:
        """θ_F and τΦ (Eq. 11): everything but the frozen D."""
        return [p for p in self.parameters() if p.requires_grad]

    # ------------------------------------------------------------------ graph pieces
    def _check(self, x_s: torch.Tensor, s: torch.Tensor) -> None:
        if x_s.dim() != 3 or x_s.shape[-1] != self.config.char_dim:
            raise MotionsError(f"TSDModel: x_s must be (B, T, {self.config.char_dim}), got {tuple(x_s.shape)}")
        if s.dim() != 1:
            raise MotionsError(f"TSDModel: s must be (B,), got {tuple(s.shape)}")

    def _canonical(self, x_s: torch.Tensor, s: torch.Tensor, f_p: torch.Tensor,
                   style: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(f_Ω (B, T', NΩ, C), root (B, T, 3), full-rate detail (B, T, N·6) or None);
        ``style`` = (μ, σ, α) for ``style_cond``."""
        cond = cond_root = None
        if self.config.style_cond and style is not None:
            mu, sigma, alpha = style
            e = self.style_embed(torch.cat([f_p, mu, sigma], dim=-1))      # (B, c_time)
            cond = alpha.to(e.dtype).reshape(-1, 1) * e                      # α = 0: unconditioned
            cond_root = self.style_root(cond)                                # (B, root_hidden)
        f_x = self.encoder(x_s, s, cond)                                    # (B, T, C)
        root = self.root_net(x_s, s, cond_root)                             # (B, T, 3)
        detail = self.detail(f_x) if self.config.detail_head else None      # (B, T, N·6)
        f_x = temporal_downsample(f_x, self.config.joint_stride)            # (B, T', C)
        if self.config.clip_style:
            f_p = torch.zeros_like(f_p)
        f_omega = self.canonical(f_p, f_x, absolute_time=self.config.absolute_time)   # Eq. 3 with f_x
        return f_omega, root, detail

    def _joints(self, f: torch.Tensor, t: int | torch.SymInt) -> torch.Tensor:
        """Diffusion decoder + heads on (B, T', NΩ, C) → (B, t, N·6) rotation channels."""
        k = self.config.joint_stride
        pos = torch.arange(f.shape[1], device=f.device, dtype=torch.float32) * float(k)
        return temporal_upsample(self.decoder(f, pos), k, t)

    # ------------------------------------------------------------------ API
    def forward(self, x_s: torch.Tensor, s: torch.Tensor, f_p: torch.Tensor, mu: torch.Tensor,
                sigma: torch.Tensor) -> TSDOutput:
        """Training pass (paper §3.3, both branches).

        x_s (B, T, N·6+3) noised normalised features, s (B,) float step, f_p (B, C) style
        feature, mu / sigma (B, C) style embedding → :class:`TSDOutput`.
        """
        self._check(x_s, s)
        b, t = x_s.shape[0], x_s.shape[1]
        f_omega, root, detail = self._canonical(x_s, s, f_p)
        styled = self._stylise(f_omega, mu, sigma)                          # (B, T', NΩ, C)
        joints = self._joints(torch.cat([f_omega, styled], dim=0), t)       # (2B, T, N·6)
        if detail is not None:
            joints = joints + torch.cat([detail, detail], dim=0)
        root2 = torch.cat([root, root], dim=0)
        x0 = torch.cat([joints, root2], dim=-1)                             # (2B, T, N·6+3)
        f_styled = temporal_upsample(styled, self.config.joint_stride, t)   # (B, T, NΩ, C)
        return TSDOutput(x0[:b], x0[b:], f_styled)

    def denoise(self, x_s: torch.Tensor, s: torch.Tensor, f_p: torch.Tensor, mu: torch.Tensor,
                sigma: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        """One inference step: x̂0ᵖ (B, T, N·6+3) from the α-blend
        ``f = (1 − α)·f_Ω + α·AdaIN(f_Ω; μ, σ)`` (DESIGN §7, paper §4.3 "Manual
        adjustment"); α (B,) float, 0 = content branch, 1 = stylised branch.
        This is the graph exported as ``denoiser.onnx``."""
        self._check(x_s, s)
        t = x_s.shape[1]
        f_omega, root, detail = self._canonical(x_s, s, f_p, (mu, sigma, alpha))
        styled = self._stylise(f_omega, mu, sigma)
        a = alpha.to(f_omega.dtype).reshape(-1, 1, 1, 1)
        f = (1.0 - a) * f_omega + a * styled
        joints = self._joints(f, t) if detail is None else self._joints(f, t) + detail
        return torch.cat([joints, root], dim=-1)


class DenoiseGraph(nn.Module):
    """``TSDModel.denoise`` as a module's ``forward`` (for ``torch.onnx.export``); inputs
    and output are named :data:`DENOISER_INPUTS` / :data:`DENOISER_OUTPUTS`."""

    def __init__(self, model: TSDModel):
        super().__init__()
        self.model = model
        self.train(model.training)     # export an eval model: the wrapper follows it

    def forward(self, x_s: torch.Tensor, s: torch.Tensor, f_p: torch.Tensor, mu: torch.Tensor,
                sigma: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        return self.model.denoise(x_s, s, f_p, mu, sigma, alpha)


# ----------------------------------------------------------------------------- cost


def measure_denoise_cost(model: TSDModel, frames: int, batch: int = 1, threads: int | None = None,
                         repeats: int = 5) -> dict[str, float]:
    """FLOPs (``FlopCounterMode``: 2 per multiply-add, matmul/conv only) and torch-eager
    wall time of one :meth:`TSDModel.denoise` step on random inputs.

    Returns {'flops', 'encoder_flops', 'canonical_flops', 'seconds'} (seconds = median of
    ``repeats`` runs after one warm-up, with ``threads`` torch threads if given).
    """
    from torch.utils.flop_counter import FlopCounterMode

    c = model.config
    was_training = model.training
    model.eval()
    g = torch.Generator().manual_seed(0)
    x = torch.randn(batch, frames, c.char_dim, generator=g)
    s = torch.full((batch,), 500.0)
    f_p, mu = torch.randn(batch, c.dim, generator=g), torch.randn(batch, c.dim, generator=g)
    sigma, alpha = torch.ones(batch, c.dim), torch.ones(batch)
    old_threads = torch.get_num_threads()
    try:
        if threads is not None:
            torch.set_num_threads(threads)
        with torch.no_grad():
            with FlopCounterMode(display=False) as fc:
                model.denoise(x, s, f_p, mu, sigma, alpha)
            with FlopCounterMode(display=False) as fe:
                f_x = model.encoder(x, s)
            with FlopCounterMode(display=False) as fd:
                model.canonical(f_p, temporal_downsample(f_x, c.joint_stride))
            model.denoise(x, s, f_p, mu, sigma, alpha)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                model.denoise(x, s, f_p, mu, sigma, alpha)
                times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(old_threads)
        model.train(was_training)
    return {"flops": float(fc.get_total_flops()), "encoder_flops": float(fe.get_total_flops()),
            "canonical_flops": float(fd.get_total_flops()), "seconds": float(np.median(times))}
