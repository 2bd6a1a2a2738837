"""Stage 1 networks: the motion style encoder E and the canonical decoder D (paper §3.1,
Eq. 1, 3, 7; DESIGN §6).

    x (B, T, in_dim) canonical motion features
      └─► E ─► f_p (B, C) style feature, f_m (B, T, C) content, μ, σ (B, C) = Linear(f_p)
                └─► D(f_p, f_m; τΩ) ─► f_Ω (B, T, NΩ, C)
                          └─► AdaIN(f_Ω; μ, σ) ─► head ─► x̂ (B, T, in_dim)   (paper Fig. 3)

Feature layout of x (the canonical ``FeatureLayout``; in_dim = 24·6 + 3 = 147): channels
``[6j, 6j+6)`` are the 6-D local rotation of canonical joint j (j = 0 is the pelvis), then
the last 3 channels are the root's (vx, vz, y). The head writes exactly this order.

Canonical token graph: NΩ = 23 tokens, one per non-root canonical joint (token i = joint
i + 1). Dropping the pelvis would cut the skeleton graph into three pieces (legs, spine),
so its children (l_hip, r_hip, spine1) are linked to each other instead: the pelvis hub is
replaced by a triangle. Â = D^-1/2 (A + I) D^-1/2 of that graph (Eq. 7). The pelvis's own
rotation and the root channels are predicted from the mean over the 23 tokens.

Cost (measured with ``torch.utils.flop_counter.FlopCounterMode``; see the module's
``measure_cost`` and the report): the joint-token decoder dominates, ≈ T·NΩ·layers·(10·C² +
2·C·ffn + attention) multiply-adds.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from motions_runtime.canonical import N_OMEGA, canonical_skeleton
from motions_runtime.errors import FormatError, MotionsError
from motions_training.nets import (
    SinusoidalPositionalEncoding,
    TopologyTokens,
    TransformerDecoderLayer,
    TransformerEncoderLayer,
    adain,
    normalized_adjacency,
)

log = logging.getLogger(__name__)

__all__ = [
    "CONFIGS",
    "CanonicalDecoder",
    "CanonicalDecoderConfig",
    "StyleEncoder",
    "StyleEncoderConfig",
    "StyleModel",
    "StyleModelConfig",
    "StyleModelOutput",
    "canonical_token_adjacency",
    "load_checkpoint",
    "style_norm",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "motions.style_model/1"
_SIGMA_EPS = 1e-4
_EXTRA_PREFIX = "__extra__."


# ----------------------------------------------------------------------------- configs


def _from_dict(cls: type, d: dict[str, Any], what: str):
    if not isinstance(d, dict):
        raise MotionsError(f"{what}: expected a dict, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise MotionsError(f"{what}: unknown field(s) {unknown}")
    return cls(**d)


def _check_transformer(what: str, dim: int, heads: int, layers: int, ffn: int,
                       dropout: float) -> None:
    if dim <= 0 or heads <= 0 or dim % heads != 0:
        raise MotionsError(f"{what}: dim {dim} must be a positive multiple of heads {heads}")
    if dim % 2 != 0:
        raise MotionsError(f"{what}: dim {dim} must be even (sinusoidal time code)")
    if layers < 1 or ffn < 1:
        raise MotionsError(f"{what}: layers and ffn must be >= 1")
    if not 0.0 <= dropout < 1.0:
        raise MotionsError(f"{what}: dropout must be in [0, 1), got {dropout}")


@dataclass(frozen=True)
class StyleEncoderConfig:
    """Motion style encoder E (paper §3.1: transformer encoder, MotionCLIP-like).

    in_dim: canonical motion feature width (147 = 24·6 + 3); dim: C; layers, heads, ffn:
    transformer sizes; dropout; max_len: longest window (frames) E is trained on — the
    sinusoidal time code works at any length, so this is metadata for data loading and
    export, not a hard limit; text_dim: width of the cross-modality (text) space for the
    cosine loss (paper Eq. 5; 384 for all-MiniLM-L6-v2, DESIGN §5).
    """

    in_dim: int = 147
    dim: int = 64
    layers: int = 2
    heads: int = 4
    ffn: int = 128
    dropout: float = 0.1
    max_len: int = 240
    text_dim: int = 384

    def __post_init__(self) -> None:
        _check_transformer("StyleEncoderConfig", self.dim, self.heads, self.layers, self.ffn,
                           self.dropout)
        for name in ("in_dim", "max_len", "text_dim"):
            if int(getattr(self, name)) <= 0:
                raise MotionsError(f"StyleEncoderConfig.{name} must be > 0")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StyleEncoderConfig:
        return _from_dict(cls, d, "StyleEncoderConfig")


@dataclass(frozen=True)
class CanonicalDecoderConfig:
    """Canonical decoder D (paper Eq. 3) and its linear head.

    num_tokens: NΩ = 23 joint tokens (canonical joints without the root); out_joint_dim: 6
    (6-D rotation per joint); root_dim: 9 = pelvis 6-D rotation + (vx, vz, y); window: radius
    w of the temporal key window — each frame's queries attend to [f_p, f_m[t−w..t+w]]
    (w = 0: the paper's two tokens [f_p, f_m[t]]); use_gcl: refine τΩ with the GCL (Eq. 7;
    False = "no GCL" ablation); use_style_key: put f_p among the keys (False = the
    MotionCLIP-style ablation without the f_p concatenation, DESIGN §6).
    """

    dim: int = 64
    layers: int = 2
    heads: int = 4
    ffn: int = 128
    dropout: float = 0.1
    num_tokens: int = N_OMEGA
    out_joint_dim: int = 6
    root_dim: int = 9
    window: int = 0
    use_gcl: bool = True
    use_style_key: bool = True

    def __post_init__(self) -> None:
        _check_transformer("CanonicalDecoderConfig", self.dim, self.heads, self.layers,
                           self.ffn, self.dropout)
        if self.num_tokens != N_OMEGA:
            raise MotionsError(f"CanonicalDecoderConfig.num_tokens must be NΩ = {N_OMEGA} "
                               f"(the canonical skeleton without its root), got {self.num_tokens}")
        if self.out_joint_dim <= 0 or self.root_dim < self.out_joint_dim:
            raise MotionsError("CanonicalDecoderConfig: need out_joint_dim > 0 and "
                               "root_dim >= out_joint_dim (root = pelvis rotation + root channels)")
        if self.window < 0:
            raise MotionsError(f"CanonicalDecoderConfig.window must be >= 0, got {self.window}")

    @property
    def num_keys(self) -> int:
        """Keys per frame: f_p (if used) + 2·window + 1 content tokens."""
        return int(self.use_style_key) + 2 * self.window + 1

    @property
    def feature_dim(self) -> int:
        """Width of the head's output: (NΩ + 1)·out_joint_dim + root channels (147)."""
        return (self.num_tokens + 1) * self.out_joint_dim + self.root_dim - self.out_joint_dim

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CanonicalDecoderConfig:
        return _from_dict(cls, d, "CanonicalDecoderConfig")


@dataclass(frozen=True)
class StyleModelConfig:
    """E + D + τΩ. Checks that E and D share C and that the head writes in_dim channels."""

    encoder: StyleEncoderConfig = dataclasses.field(default_factory=StyleEncoderConfig)
    decoder: CanonicalDecoderConfig = dataclasses.field(default_factory=CanonicalDecoderConfig)

    def __post_init__(self) -> None:
        if self.encoder.dim != self.decoder.dim:
            raise MotionsError(f"StyleModelConfig: encoder.dim {self.encoder.dim} != "
                               f"decoder.dim {self.decoder.dim}")
        if self.encoder.in_dim != self.decoder.feature_dim:
            raise MotionsError(f"StyleModelConfig: encoder.in_dim {self.encoder.in_dim} != "
                               f"decoder head width {self.decoder.feature_dim}")

    @property
    def dim(self) -> int:
        return self.encoder.dim

    def to_dict(self) -> dict[str, Any]:
        return {"encoder": self.encoder.to_dict(), "decoder": self.decoder.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StyleModelConfig:
        if not isinstance(d, dict) or set(d) != {"encoder", "decoder"}:
            raise MotionsError("StyleModelConfig: expected a dict with keys 'encoder', 'decoder'")
        return cls(StyleEncoderConfig.from_dict(d["encoder"]),
                   CanonicalDecoderConfig.from_dict(d["decoder"]))


CONFIGS: dict[str, StyleModelConfig] = {
    # As published (paper §4.1 / MotionCLIP sizes): C = 512, 4 + 4 layers, 8 heads.
    "paper": StyleModelConfig(
        StyleEncoderConfig(dim=512, layers=4, heads=8, ffn=1024, dropout=0.1, max_len=240),
        CanonicalDecoderConfig(dim=512, layers=4, heads=8, ffn=1024, dropout=0.1)),
    # Sized for 2 CPU cores: E + D on a 240-frame window ≈ 1 GFLOP (FlopCounterMode).
    "cpu": StyleModelConfig(
        StyleEncoderConfig(dim=64, layers=2, heads=4, ffn=128, dropout=0.1, max_len=240),
        CanonicalDecoderConfig(dim=64, layers=2, heads=4, ffn=96, dropout=0.1)),
    # CI smoke tests only.
    "tiny": StyleModelConfig(
        StyleEncoderConfig(dim=16, layers=1, heads=2, ffn=32, dropout=0.0, max_len=64),
        CanonicalDecoderConfig(dim=16, layers=1, heads=2, ffn=32, dropout=0.0, window=1)),
}


# ----------------------------------------------------------------------------- graph


def canonical_token_adjacency() -> np.ndarray:
    """Normalised adjacency Â (NΩ, NΩ) = (23, 23) float32 of the canonical joint tokens.

    Token i is canonical joint i + 1. Edges are the canonical parent links without the
    pelvis, plus a triangle between the pelvis's children (l_hip, r_hip, spine1) so the
    graph stays connected; then Â = D^-1/2 (A + I) D^-1/2 (paper Eq. 7).
    """
    sk = canonical_skeleton()
    j = len(sk)
    a = np.zeros((j, j))
    for i, p in enumerate(sk.parents):
        if p >= 0:
            a[i, p] = a[p, i] = 1.0
    root = sk.roots[0]
    kids = sk.children(root)
    for u in kids:
        for v in kids:
            if u != v:
                a[u, v] = 1.0
    keep = [i for i in range(j) if i != root]
    assert len(keep) == N_OMEGA
    return normalized_adjacency(a[np.ix_(keep, keep)])


# ----------------------------------------------------------------------------- E


class StyleEncoder(nn.Module):
    """Motion style encoder E (paper Eq. 1, §3.1): a pre-LN transformer encoder over the
    frames with a learned style token prepended.

    forward(x (B, T, in_dim), padding_mask (B, T) bool, True = padded frame) →
    (f_p (B, C) style token output, f_m (B, T, C) per-frame content features,
    μ (B, C), σ (B, C)) with [μ, σ_raw] = Linear(f_p) and σ = softplus(σ_raw) + 1e-4 > 0
    (initialised so that σ ≈ 1). Frames carry a sinusoidal code of their index, so E is
    order-sensitive; the style token has none. f_p and f_m pass a final LayerNorm.
    """

    def __init__(self, config: StyleEncoderConfig):
        super().__init__()
        c = config
        self.config = c
        self.in_proj = nn.Linear(c.in_dim, c.dim)
        self.style_token = nn.Parameter(torch.randn(c.dim) * 0.02)
        self.time_code = SinusoidalPositionalEncoding(c.dim)
        self.layers = nn.ModuleList(
            TransformerEncoderLayer(c.dim, c.heads, c.ffn, c.dropout) for _ in range(c.layers))
        self.norm = nn.LayerNorm(c.dim)
        self.style_head = nn.Linear(c.dim, 2 * c.dim)          # → μ, σ_raw
        with torch.no_grad():                                  # softplus(0.5413) = 1
            self.style_head.bias[c.dim:].fill_(0.5413)
        self.text_proj = nn.Linear(c.dim, c.text_dim)

    def forward(self, x: torch.Tensor, padding_mask: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        b, t = x.shape[0], x.shape[1]
        pos = torch.arange(t, device=x.device, dtype=torch.float32)
        h = self.in_proj(x) + self.time_code(pos)                         # (B, T, C)
        tok = self.style_token.reshape(1, 1, -1).expand(b, 1, -1)         # (B, 1, C)
        h = torch.cat([tok, h], dim=1)                                    # (B, 1+T, C)
        mask = None
        if padding_mask is not None:
            mask = torch.cat([torch.zeros_like(padding_mask[:, :1]), padding_mask], dim=1)
        for layer in self.layers:
            h = layer(h, key_padding_mask=mask)
        h = self.norm(h)
        f_p, f_m = h[:, 0], h[:, 1:]
        mu, sigma = self.style_embedding(f_p)
        return f_p, f_m, mu, sigma

    def style_embedding(self, f_p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """f_p (B, C) → μ (B, C), σ (B, C) > 0 (the linear mapping of paper §3)."""
        mu, s = self.style_head(f_p).chunk(2, dim=-1)
        return mu, F.softplus(s) + _SIGMA_EPS

    def project_text(self, f_p: torch.Tensor) -> torch.Tensor:
        """f_p (B, C) → (B, text_dim), compared by cosine with text embeddings (Eq. 5)."""
        return self.text_proj(f_p)


# ----------------------------------------------------------------------------- D


class CanonicalDecoder(nn.Module):
    """Canonical decoder D (paper Eq. 3) with the canonical TET τΩ and the linear head.

    Per frame t, the NΩ queries are GCL(τΩ) (NΩ, C) + a (learned projection of a)
    sinusoidal code of t; the keys/values are [f_p, f_m[t−w], …, f_m[t+w]] (LayerNorm'd,
    plus a learned embedding per key slot; neighbours outside the clip or padded are
    masked). Frames are independent given their keys, so the cost is linear in T: the
    attention runs on (B, T, NΩ, C) queries vs (B, T, K, C) keys, K = config.num_keys.

    forward(f_p (B, C), f_m (B, T, C), padding_mask (B, T) bool, True = padded)
    → f_Ω (B, T, NΩ, C). :meth:`head` maps f_Ω back to canonical features (B, T, in_dim).
    """

    def __init__(self, config: CanonicalDecoderConfig, adjacency: np.ndarray | None = None):
        super().__init__()
        c = config
        self.config = c
        adjacency = canonical_token_adjacency() if adjacency is None else adjacency
        if np.asarray(adjacency).shape != (c.num_tokens, c.num_tokens):
            raise MotionsError(f"CanonicalDecoder: adjacency must be ({c.num_tokens}, "
                               f"{c.num_tokens}), got {np.asarray(adjacency).shape}")
        self.tet = TopologyTokens(adjacency, c.dim, use_gcl=c.use_gcl)    # τΩ
        self.time_code = SinusoidalPositionalEncoding(c.dim)
        self.time_proj = nn.Linear(c.dim, c.dim)
        nn.init.normal_(self.time_proj.weight, std=0.02)
        nn.init.zeros_(self.time_proj.bias)
        self.memory_norm = nn.LayerNorm(c.dim)
        self.key_embed = nn.Parameter(torch.randn(c.num_keys, c.dim) * 0.02)
        self.layers = nn.ModuleList(
            TransformerDecoderLayer(c.dim, c.heads, c.ffn, c.dropout) for _ in range(c.layers))
        self.norm = nn.LayerNorm(c.dim)
        self.joint_head = nn.Linear(c.dim, c.out_joint_dim)
        self.root_head = nn.Linear(c.dim, c.root_dim)

    def _memory(self, f_p: torch.Tensor, f_m: torch.Tensor,
                padding_mask: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Keys/values (B, T, K, C) and their mask (B, T, K) (True = ignore) or None."""
        b, t = f_m.shape[0], f_m.shape[1]
        w = self.config.window
        if w == 0:
            content = f_m.unsqueeze(2)                                    # (B, T, 1, C)
            mask = None
        else:
            padded = F.pad(f_m, (0, 0, w, w))                             # (B, T+2w, C)
            content = torch.stack([padded[:, k:k + t] for k in range(2 * w + 1)], dim=2)
            pos = torch.arange(t, device=f_m.device).unsqueeze(1) + \
                torch.arange(-w, w + 1, device=f_m.device).unsqueeze(0)   # (T, 2w+1)
            outside = (pos < 0) | (pos >= t)
            mask = outside.unsqueeze(0).expand(b, t, 2 * w + 1)
            if padding_mask is not None:
                pm = F.pad(padding_mask.to(torch.float32), (w, w), value=1.0) > 0.5
                pm = torch.stack([pm[:, k:k + t] for k in range(2 * w + 1)], dim=2)
                centre = torch.zeros_like(pm)
                centre[:, :, w] = True                                    # never mask f_m[t]
                mask = mask | (pm & ~centre)
        keys = [content]
        if self.config.use_style_key:
            keys.insert(0, f_p.reshape(b, 1, 1, -1).expand(b, t, 1, f_p.shape[-1]))
            if mask is not None:
                mask = torch.cat([torch.zeros_like(mask[:, :, :1]), mask], dim=2)
        memory = self.memory_norm(torch.cat(keys, dim=2)) + self.key_embed  # (B, T, K, C)
        return memory, mask

    def forward(self, f_p: torch.Tensor, f_m: torch.Tensor,
                padding_mask: torch.Tensor | None = None, absolute_time: bool = True) -> torch.Tensor:
        """f_p (B, C), f_m (B, T, C) → f_Ω (B, T, NΩ, C). ``absolute_time=False`` gives every
        frame the time code of frame 0: a single-clip model that sees absolute frame
        positions can tie the clip's phase to them (docs/training.md, "Why α = 1 was static")."""
        b, t = f_m.shape[0], f_m.shape[1]
        memory, mask = self._memory(f_p, f_m, padding_mask)
        if absolute_time:
            pos = torch.arange(t, device=f_m.device, dtype=torch.float32)
        else:
            pos = torch.zeros(1, device=f_m.device)                       # one code for every frame
        time = self.time_proj(self.time_code(pos))                        # (T or 1, C)
        h = (self.tet().unsqueeze(0) + time.unsqueeze(1)).unsqueeze(0)    # (1, T or 1, NΩ, C)
        if self.training:
            # dropout draws its masks per (sample, frame, token): give each its own query
            h = h.expand(b, t, -1, -1)                                    # (B, T, NΩ, C)
        # else the first layer's self-attention runs once on the queries, not once per
        # frame (the same function; a graph's optimiser folds it into a constant), and the
        # cross-attention broadcasts them to (B, T, NΩ, C) (docs/performance.md, "Queries computed once")
        for layer in self.layers:
            h = layer(h, memory, memory_mask=mask)
        return self.norm(h)                                               # f_Ω

    def head(self, f_omega: torch.Tensor) -> torch.Tensor:
        """The final linear layer: f_Ω (B, T, NΩ, C) → canonical features (B, T, in_dim)
        in FeatureLayout order [pelvis 6-D, joints 1..23 6-D, vx, vz, y]. The pelvis and
        root channels come from root_head of the token mean (also used by Eq. 10)."""
        joints = self.joint_head(f_omega)                                 # (B, T, NΩ, 6)
        root = self.root_head(f_omega.mean(dim=-2))                       # (B, T, 9)
        j = self.config.out_joint_dim
        return torch.cat([root[..., :j], joints.flatten(-2), root[..., j:]], dim=-1)


# ----------------------------------------------------------------------------- E + D


class StyleModelOutput(NamedTuple):
    x_hat: torch.Tensor     # (B, T, in_dim) reconstruction (paper Fig. 3)
    f_p: torch.Tensor       # (B, C)
    f_m: torch.Tensor       # (B, T, C)
    mu: torch.Tensor        # (B, C)
    sigma: torch.Tensor     # (B, C)
    f_omega: torch.Tensor   # (B, T, NΩ, C), before AdaIN


class StyleModel(nn.Module):
    """Stage 1 model: E, D and τΩ (``decoder.tet``), trained jointly (paper Eq. 6)."""

    def __init__(self, config: StyleModelConfig):
        super().__init__()
        self.config = config
        self.encoder = StyleEncoder(config.encoder)
        self.decoder = CanonicalDecoder(config.decoder)

    @property
    def tau_omega(self) -> TopologyTokens:
        """The canonical TET τΩ (with its GCL); lives in the decoder."""
        return self.decoder.tet

    def forward(self, x: torch.Tensor, padding_mask: torch.Tensor | None = None
                ) -> StyleModelOutput:
        """x (B, T, in_dim) → :class:`StyleModelOutput`; x̂ = head(AdaIN(D(E(x)), μ, σ))."""
        f_p, f_m, mu, sigma = self.encoder(x, padding_mask)
        f_omega = self.decoder(f_p, f_m, padding_mask)
        x_hat = self.decoder.head(adain(f_omega, mu, sigma, padding_mask=padding_mask))
        return StyleModelOutput(x_hat, f_p, f_m, mu, sigma, f_omega)

    def reconstruct(self, x: torch.Tensor, padding_mask: torch.Tensor | None = None
                    ) -> torch.Tensor:
        """x (B, T, in_dim) → x̂ (B, T, in_dim) = head(AdaIN(D(E(x)); μ, σ))."""
        return self.forward(x, padding_mask).x_hat


# ----------------------------------------------------------------------------- checkpoints


def save_checkpoint(path: str | os.PathLike, model: StyleModel,
                    extra: dict[str, Any] | None = None) -> None:
    """Write ``model``'s weights, config and ``extra`` to one safetensors file (no pickle).

    ``extra`` values that are numpy arrays / tensors are stored as tensors (e.g. feature
    normalisation stats); everything else must be JSON-serialisable and goes to the header
    metadata. Written atomically (``motions_runtime.fileio.atomic_path``).
    """
    from safetensors.torch import save_file

    path = Path(path)
    extra = dict(extra or {})
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    plain: dict[str, Any] = {}
    for k, v in extra.items():
        if isinstance(v, (np.ndarray, torch.Tensor)):
            tensors[_EXTRA_PREFIX + k] = torch.as_tensor(np.asarray(v) if isinstance(
                v, np.ndarray) else v.detach().cpu()).contiguous()
        else:
            plain[k] = v
    try:
        meta = {"format": CHECKPOINT_FORMAT, "config": json.dumps(model.config.to_dict()),
                "extra": json.dumps(plain)}
    except TypeError as e:
        raise FormatError(path, f"extra is not JSON-serialisable: {e}") from None
    if not path.parent.is_dir():
        raise FormatError(path, "directory does not exist")
    from motions_runtime.fileio import atomic_path

    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    log.info("saved style model checkpoint %s (%d tensors)", path, len(tensors))


def load_checkpoint(path: str | os.PathLike) -> tuple[StyleModel, dict[str, Any]]:
    """Read a :func:`save_checkpoint` file → (model in eval mode, extra). Tensor-valued
    extras come back as numpy arrays. Raises :class:`FormatError` on any problem."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "no such checkpoint file")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise FormatError(path, f"not a readable safetensors file ({e})") from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise FormatError(path, f"format is {meta.get('format')!r}, expected "
                                f"{CHECKPOINT_FORMAT!r}")
    try:
        config = StyleModelConfig.from_dict(json.loads(meta["config"]))
        extra: dict[str, Any] = json.loads(meta.get("extra", "{}"))
    except (KeyError, json.JSONDecodeError, TypeError, MotionsError) as e:
        raise FormatError(path, f"bad config/extra metadata ({e})") from None
    state = {}
    for k, v in tensors.items():
        if k.startswith(_EXTRA_PREFIX):
            extra[k[len(_EXTRA_PREFIX):]] = v.numpy()
        else:
            state[k] = v
    model = StyleModel(config)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise FormatError(path, f"weights do not match the config: missing {sorted(missing)}, "
                                f"unexpected {sorted(unexpected)}")
    model.eval()
    return model, extra


def style_norm(extra: dict[str, Any], path: str | os.PathLike = "style model") -> NormStats:
    """The canonical feature normalisation a style model was trained with (the
    ``norm_mean`` / ``norm_std`` of its checkpoint's ``extra``, :func:`load_checkpoint`)."""
    from motions_runtime.features import NormStats

    missing = [k for k in ("norm_mean", "norm_std") if k not in extra]
    if missing:
        raise FormatError(path, f"style model checkpoint lacks {missing}")
    return NormStats(np.asarray(extra["norm_mean"]), np.asarray(extra["norm_std"]))


# ----------------------------------------------------------------------------- cost


def measure_cost(config: StyleModelConfig, frames: int, batch: int = 1) -> dict[str, float]:
    """FLOPs (``FlopCounterMode``, 2 per multiply-add, matmuls only) of one eval forward
    of E and of D on ``frames`` frames: {'encoder': ..., 'decoder': ..., 'total': ...}."""
    from torch.utils.flop_counter import FlopCounterMode

    model = StyleModel(config).eval()
    x = torch.randn(batch, frames, config.encoder.in_dim)
    with torch.no_grad():
        with FlopCounterMode(display=False) as fe:
            f_p, f_m, mu, sigma = model.encoder(x)
        with FlopCounterMode(display=False) as fd:
            f = model.decoder(f_p, f_m)
            model.decoder.head(adain(f, mu, sigma))
    e, d = float(fe.get_total_flops()), float(fd.get_total_flops())
    return {"encoder": e, "decoder": d, "total": e + d}
