"""A bank of style prompts in the cross-modality space, for text and image prompts (numpy).

The style encoder E maps a canonical motion to (f_p, μ, σ), and its projection proj(f_p)
is aligned with the 384-d text space (paper Eq. 5). A text or image prompt gives a 384-d
vector z, not f_p: the bank turns it into (f_p, μ, σ) by a soft nearest-neighbour lookup
among the style library's prompt motions,

    w = softmax(cos(z, proj(f_p_i)) / temperature) over the top-k entries
    f_p = Σ w_i f_p_i,   μ = Σ w_i μ_i,   σ = Σ w_i σ_i.

This keeps every (f_p, μ, σ) on the manifold E was trained on (a regression from text to
f_p would not), and it is the same computation in training and in the runtime.

The similarity mixes two views of each entry (``text_weight`` = w, stored in the bank):

    score_i = (1 − w) · cos(z, proj(f_p_i)) + w · cos(z, label_i)

where ``label_i`` is the mean text embedding of the training phrases of entry i's style.
Text-to-text similarity in the MiniLM space is far more reliable than the learned
text-to-motion alignment of a small CPU model (held-out top-1 0.30, docs/style-embedding.md),
so the label term steers a prompt to the styles whose phrases it resembles, and the motion
term ranks the entries within and across them. w = 0 is the pure cross-modal lookup.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from motions_runtime.errors import MotionsError


#: the bank lookup's neighbour count and softmax temperature: :meth:`StyleBank.lookup`'s
#: defaults, and what an exported bundle's manifest names (``style_bank.k`` / ``.temperature``)
LOOKUP_K = 8
LOOKUP_TEMPERATURE = 0.05

#: what a :class:`LookupReport` lists: at most REPORT_TOP styles, each with a summed lookup
#: weight of at least REPORT_MIN_WEIGHT
REPORT_TOP = 3
REPORT_MIN_WEIGHT = 0.05

#: Match strength (the best :meth:`StyleBank.scores` of a prompt) below which a prompt
#: "matches no style well", and the typical match of what the bank was built from. Measured
#: 2026-12-21 on the three bundled bundles (their banks are the same arrays) by
#: ``.venv/bin/python benchmarks/style_match.py`` (docs/style-embedding.md, "Match strength").
#: Text: the 75 training phrases score 0.420-0.870 (median 0.639), 46 gibberish and off-topic
#: strings -0.018-0.358; the bound is the middle of that gap. Held-out paraphrases score
#: 0.251-0.690: the 4 under the bound all reach a wrong style. Image and video prompts share
#: the text space and its bounds (the two scikit-learn photos: 0.26-0.29, weak).
WEAK_MATCH = 0.39
TYPICAL_MATCH = 0.64
#: Motion (the style encoder's ``proj`` of the clip, scored as a text vector is): the 19
#: bundled human clips score 0.759-0.882 (median 0.85), random joint rotations 0.483-0.517
#: (8 of 10 seeds; 2 are refused as not human before the encoder); the bound is the middle
#: of that gap. A pose held still scores 0.88: the motion match says
#: that E sees a human motion, not that the clip has a style.
WEAK_MOTION_MATCH = 0.64
TYPICAL_MOTION_MATCH = 0.85


@dataclass(frozen=True)
class LookupReport:
    """What a prompt reached in the bank (for the user; the style code is not changed).

    ``styles``: ((style, weight), ...), the lookup's softmax weights summed per style,
    heaviest first, at most ``REPORT_TOP`` of them with weight >= ``REPORT_MIN_WEIGHT``
    (so they may sum to less than 1). ``match``: the best similarity of the prompt vector
    to any bank entry (:meth:`StyleBank.scores`, the very score the lookup ranks by; a
    cosine mix in [-1, 1]). ``weak_below`` / ``typical``: the route's calibrated bounds
    (``WEAK_MATCH`` / ``TYPICAL_MATCH``, or the motion ones)."""

    styles: tuple[tuple[str, float], ...]
    match: float
    weak_below: float = WEAK_MATCH
    typical: float = TYPICAL_MATCH

    @property
    def weak(self) -> bool:
        """True when the prompt matches no bank entry well (``match < weak_below``)."""
        return self.match < self.weak_below

    def describe(self) -> str:
        """``"old 0.82, sad 0.11, tiptoe 0.07"``."""
        return ", ".join(f"{s} {w:.2f}" for s, w in self.styles)


@dataclass(frozen=True, eq=False)
class StyleBank:
    """Arrays of N prompt motions: ``proj`` (N, 384) unit vectors, ``f_p`` (N, C),
    ``mu`` (N, C), ``sigma`` (N, C); ``styles`` (N,) the style name of each entry."""

    proj: np.ndarray
    f_p: np.ndarray
    mu: np.ndarray
    sigma: np.ndarray
    styles: tuple[str, ...]
    label: np.ndarray | None = None   # (N, 384) style-phrase embeddings, or None
    text_weight: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.styles)
        if self.label is None:
            object.__setattr__(self, "label", np.zeros_like(np.asarray(self.proj, np.float32)))
        if not 0.0 <= float(self.text_weight) <= 1.0:
            raise MotionsError(f"style bank: text_weight must be in [0, 1], got {self.text_weight}")
        object.__setattr__(self, "text_weight", float(self.text_weight))
        for name in ("proj", "f_p", "mu", "sigma", "label"):
            a = np.asarray(getattr(self, name), np.float32)
            if a.ndim != 2 or a.shape[0] != n or not np.all(np.isfinite(a)):
                raise MotionsError(f"style bank: {name} must be finite ({n}, D), got {a.shape}")
            object.__setattr__(self, name, a)
        for name in ("proj", "label"):
            # unit rows; rows already unit (to float32 rounding) are kept as they are, so that
            # a bank read back from its file is the same bytes (``motions-export rebank`` of a
            # fresh export is then a no-op)
            a = getattr(self, name)
            norm = np.linalg.norm(a, axis=1, keepdims=True)
            unit = np.abs(norm - 1.0) <= 1e-6
            object.__setattr__(self, name, np.where(unit, a, a / np.maximum(norm, 1e-8)).astype(np.float32))
        object.__setattr__(self, "styles", tuple(self.styles))

    def scores(self, z: np.ndarray) -> np.ndarray:
        """Similarity of a prompt vector z (384,) to every entry, (N,) (module docstring)."""
        z = np.asarray(z, np.float32).reshape(-1)
        if z.shape[0] != self.proj.shape[1]:
            raise MotionsError(f"style bank: prompt vector has {z.shape[0]} dims, the bank {self.proj.shape[1]}")
        z = z / max(float(np.linalg.norm(z)), 1e-8)
        w = self.text_weight
        return (1.0 - w) * (self.proj @ z) + w * (self.label @ z)

    def lookup_weights(self, z: np.ndarray, k: int = LOOKUP_K,
                       temperature: float = LOOKUP_TEMPERATURE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lookup's neighbours of z (384,): top (k,) entry indices, best first, their
        softmax weights w (k,) (sum 1), and the scores (N,) of every entry."""
        cos = self.scores(z)
        k = max(1, min(k, len(cos)))
        top = np.argsort(-cos)[:k]
        w = np.exp((cos[top] - cos[top].max()) / temperature)
        return top, w / w.sum(), cos

    def lookup(self, z: np.ndarray, k: int = LOOKUP_K, temperature: float = LOOKUP_TEMPERATURE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f_p, μ, σ), each (C,), for a prompt vector z (384,) in the text space."""
        top, w, _ = self.lookup_weights(z, k, temperature)
        return w @ self.f_p[top], w @ self.mu[top], w @ self.sigma[top]

    def report(self, z: np.ndarray, k: int = LOOKUP_K, temperature: float = LOOKUP_TEMPERATURE, *,
               weak_below: float = WEAK_MATCH, typical: float = TYPICAL_MATCH) -> LookupReport:
        """What :meth:`lookup` of z (384,) reaches, by style, and how well z matches the bank."""
        top, w, cos = self.lookup_weights(z, k, temperature)
        by_style: dict[str, float] = {}
        for i, wi in zip(top, w):
            by_style[self.styles[i]] = by_style.get(self.styles[i], 0.0) + float(wi)
        ranked = sorted(by_style.items(), key=lambda sw: -sw[1])
        kept = tuple((s, wi) for s, wi in ranked[:REPORT_TOP] if wi >= REPORT_MIN_WEIGHT)
        return LookupReport(kept, float(cos[top[0]]), float(weak_below), float(typical))

    def nearest_styles(self, z: np.ndarray, k: int = 5) -> list[tuple[str, float]]:
        """The styles of the k nearest bank entries with their score (for explanations)."""
        cos = self.scores(z)
        return [(self.styles[i], float(cos[i])) for i in np.argsort(-cos)[:k]]

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"proj": self.proj, "f_p": self.f_p, "mu": self.mu, "sigma": self.sigma,
                "styles": np.array(self.styles), "label": self.label,
                "text_weight": np.array(self.text_weight, np.float32)}

    @classmethod
    def from_arrays(cls, d) -> "StyleBank":
        keys = set(d.keys()) if hasattr(d, "keys") else set(d)
        return cls(d["proj"], d["f_p"], d["mu"], d["sigma"], tuple(str(s) for s in d["styles"]),
                   d["label"] if "label" in keys else None,
                   float(d["text_weight"]) if "text_weight" in keys else 0.0)


# --------------------------------------------------------------------------- reading
#: the arrays of a bank file (``StyleBank.to_arrays``) -> their number of dimensions;
#: the first five are required
BANK_ARRAYS: dict[str, int] = {"proj": 2, "f_p": 2, "mu": 2, "sigma": 2, "styles": 1, "label": 2, "text_weight": 0}


def check_bank_headers(path, zf) -> None:
    """Refuse a bank file by what its ``.npy`` headers declare, before any array is read:
    every required array present, floats (styles: text) of the expected rank, one row per
    entry, at most ``limits.MAX_BANK_ENTRIES`` entries and ``MAX_BUNDLE_DIM`` columns, and
    no array declaring more bytes than its zip member holds (or than ``MAX_INPUT_BYTES`` in
    all). ``zf`` is the open ``zipfile.ZipFile``; raises ``BundleError`` naming ``path``."""
    from numpy.lib import format as npf

    from motions_runtime import limits
    from motions_runtime.bundle import BundleError

    members = {i.filename.removesuffix(".npy"): i for i in zf.infolist() if i.filename.endswith(".npy")}
    missing = [k for k in list(BANK_ARRAYS)[:5] if k not in members]
    if missing:
        raise BundleError(path, f"style bank: missing arrays {missing}")
    rows, total = {}, 0
    for key, ndim in BANK_ARRAYS.items():
        if key not in members:
            continue
        with zf.open(members[key]) as f:
            version = npf.read_magic(f)
            if version not in ((1, 0), (2, 0)):
                raise BundleError(path, f"style bank: {key} has .npy format version {version}")
            read = npf.read_array_header_1_0 if version == (1, 0) else npf.read_array_header_2_0
            shape, _, dtype = read(f)
            header = f.tell()
        text = key == "styles"
        if dtype.hasobject or dtype.kind != ("U" if text else "f") or len(shape) != ndim:
            raise BundleError(path, f"style bank: {key} must be {ndim}-d {'text' if text else 'floats'}, "
                                    f"got {len(shape)}-d {dtype}")
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize if all(0 <= s < 2**40 for s in shape) else -1
        total += max(nbytes, 0)
        if nbytes < 0 or nbytes > members[key].file_size - header or total > limits.MAX_INPUT_BYTES:
            raise BundleError(path, f"style bank: {key} declares shape {shape} of {dtype}, more than the file holds "
                                    f"or the limit of {limits.MAX_INPUT_BYTES} bytes")
        if ndim:
            rows[key] = shape[0]
        if ndim == 2 and not 1 <= shape[1] <= limits.MAX_BUNDLE_DIM:
            raise BundleError(path, f"style bank: {key} has {shape[1]} columns, outside 1..{limits.MAX_BUNDLE_DIM}")
    n = rows["proj"]
    if not 1 <= n <= limits.MAX_BANK_ENTRIES:
        raise BundleError(path, f"style bank: {n} entries is outside 1..{limits.MAX_BANK_ENTRIES} "
                                f"($MOTIONS_MAX_BANK_ENTRIES)")
    odd = {k: r for k, r in rows.items() if r != n}
    if odd:
        raise BundleError(path, f"style bank: proj has {n} rows but {odd}")


def read_bank_arrays(path) -> dict[str, np.ndarray]:
    """The arrays of a bank file (``style_bank.npz``), their headers checked first
    (:func:`check_bank_headers`); unknown members are not read. ``BundleError`` naming
    ``path`` for anything unreadable."""
    import zipfile
    import zlib

    from motions_runtime import limits
    from motions_runtime.bundle import BundleError

    try:
        limits.check_size(path, os.stat(path).st_size, limits.MAX_INPUT_BYTES, "style bank")
        with zipfile.ZipFile(path) as zf:
            check_bank_headers(path, zf)
        with np.load(path, allow_pickle=False) as d:
            return {k: d[k] for k in BANK_ARRAYS if k in d.files}
    except MotionsError:  # BundleError, FormatError: they name the file already
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        first = (str(e).strip().splitlines() or [type(e).__name__])[0][:120]  # numpy's may span lines
        raise BundleError(path, f"cannot read the style bank: {first}") from None


def load_bank(path) -> StyleBank:
    """The :class:`StyleBank` of a bank file (:func:`read_bank_arrays`); ``BundleError``."""
    from motions_runtime.bundle import BundleError

    arrays = read_bank_arrays(path)
    try:
        return StyleBank.from_arrays(arrays)
    except MotionsError as e:
        raise BundleError(path, str(e)) from None
