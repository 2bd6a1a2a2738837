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
    #: "embedding": ``styles`` are the bank lookup's; "traits": a motion prompt recognised
    #: by its measured traits (:class:`TraitTable`), ``styles`` are the table's weights and
    #: ``distance`` its distance to the nearest style (RMS standard deviations)
    basis: str = "embedding"
    distance: float | None = None

    @property
    def weak(self) -> bool:
        """True when the prompt matches no bank entry well (``match < weak_below``)."""
        return self.match < self.weak_below

    def describe(self) -> str:
        """``"old 0.82, sad 0.11, tiptoe 0.07"``."""
        return ", ".join(f"{s} {w:.2f}" for s, w in self.styles)


# --------------------------------------------------------------------------- traits
#: The optional arrays of a bank with a trait table (:meth:`TraitTable.to_arrays`) -> ndim.
TRAIT_ARRAYS: dict[str, int] = {"trait_styles": 1, "trait_contents": 1, "trait_mean": 2, "trait_scale": 1}
#: A motion prompt whose traits lie within this distance (RMS over the traits of the
#: difference in standard deviations) of a labelled style's mean is recognised by them.
#: Measured 2026-12-21 on Bandai-Namco-Research-Motiondataset-2 (``python
#: benchmarks/real_trait_table.py``, docs/evaluation.md "Motion prompts by their traits"): the
#: 49 held-out takes lie 0.02-0.31 from their own style's mean (all 49 nearest to it); of 28
#: human clips by other performers (DeepMimic, CMU, boxing, 0 A.D.) the nearest lie 0.29-0.58
#: (walks and turns, all nearest "elderly"), the rest 0.76-4.8. The bound sits just above the
#: held-out takes: a table of one performer per style recognises that performer's style,
#: and a clip from elsewhere goes through the style encoder.
TRAIT_MATCH = 0.35
#: Softmax temperature (in the same distance) of the styles' weights.
TRAIT_TEMPERATURE = 0.05


@dataclass(frozen=True, eq=False)
class TraitTable:
    """Mean traits (``style_traits.TRAIT_NAMES``) of labelled takes per (style, content),
    measured on their canonical retargets: ``styles`` / ``contents`` (M,), ``mean`` (M, T),
    ``scale`` (T,) the per-trait standard deviation they are compared in."""

    styles: tuple[str, ...]
    contents: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray

    def __post_init__(self) -> None:
        from motions_runtime.style_traits import TRAIT_NAMES

        m = len(self.styles)
        mean = np.asarray(self.mean, np.float64)
        scale = np.asarray(self.scale, np.float64).reshape(-1)
        if len(self.contents) != m or mean.shape != (m, len(TRAIT_NAMES)) or m < 1:
            raise MotionsError(f"style bank: trait table must be ({m} >= 1, {len(TRAIT_NAMES)}) means for "
                               f"{len(self.contents)} contents, got {mean.shape}")
        if scale.shape != (len(TRAIT_NAMES),) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise MotionsError(f"style bank: trait_scale must be {len(TRAIT_NAMES)} positive numbers, got {scale.shape}")
        if not np.all(np.isfinite(mean)):
            raise MotionsError("style bank: trait_mean holds NaN or inf")
        object.__setattr__(self, "styles", tuple(str(x) for x in self.styles))
        object.__setattr__(self, "contents", tuple(str(x) for x in self.contents))
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "scale", scale)

    def distances(self, t: np.ndarray) -> np.ndarray:
        """(M,) RMS over the traits of ``(mean - t) / scale`` for a trait vector t (T,)."""
        t = np.asarray(t, np.float64).reshape(-1)
        return np.sqrt((((self.mean - t) / self.scale) ** 2).mean(axis=1))

    def report(self, t: np.ndarray, weak_above: float = TRAIT_MATCH,
               temperature: float = TRAIT_TEMPERATURE) -> LookupReport | None:
        """The styles a clip of traits t (T,) is recognised as (softmax over each style's
        nearest content of ``-distance / temperature``), or None when its nearest style is
        farther than ``weak_above`` (not one of the table's performers' styles)."""
        d = self.distances(t)
        if not np.isfinite(d).all():
            return None
        best: dict[str, float] = {}
        for s, di in zip(self.styles, d):
            best[s] = min(best.get(s, np.inf), float(di))
        names = sorted(best, key=best.get)
        if best[names[0]] > weak_above:
            return None
        w = np.exp(-(np.array([best[n] for n in names]) - best[names[0]]) / temperature)
        w /= w.sum()
        kept = tuple((n, float(wi)) for n, wi in list(zip(names, w))[:REPORT_TOP] if wi >= REPORT_MIN_WEIGHT)
        return LookupReport(kept, float("nan"), basis="traits", distance=best[names[0]])

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"trait_styles": np.array(self.styles), "trait_contents": np.array(self.contents),
                "trait_mean": self.mean.astype(np.float32), "trait_scale": self.scale.astype(np.float32)}

    @classmethod
    def from_arrays(cls, d) -> "TraitTable | None":
        keys = set(d.keys()) if hasattr(d, "keys") else set(d)
        if not keys & set(TRAIT_ARRAYS):
            return None
        missing = sorted(set(TRAIT_ARRAYS) - keys)
        if missing:
            raise MotionsError(f"style bank: trait table lacks {missing}")
        return cls(tuple(d["trait_styles"]), tuple(d["trait_contents"]), d["trait_mean"], d["trait_scale"])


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
    traits: TraitTable | None = None  # labelled takes' mean traits, for motion prompts (or None)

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

    def style_vector(self, weights: dict[str, float] | tuple[tuple[str, float], ...]) -> np.ndarray:
        """The text-space vector (384,) of a mix of styles: the unit weighted sum of their
        ``label`` rows (what their training phrases say), for a lookup as a text prompt of
        those styles would make. ``MotionsError`` when no weighted style is in the bank."""
        z = np.zeros(self.label.shape[1], np.float64)
        for name, w in dict(weights).items():
            rows = [i for i, s in enumerate(self.styles) if s == name]
            if rows:
                z += float(w) * self.label[rows[0]]
        n = float(np.linalg.norm(z))
        if not n > 1e-8:
            raise MotionsError(f"style bank: none of the styles {sorted(dict(weights))} has a label in the bank")
        return (z / n).astype(np.float32)

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {"proj": self.proj, "f_p": self.f_p, "mu": self.mu, "sigma": self.sigma,
               "styles": np.array(self.styles), "label": self.label,
               "text_weight": np.array(self.text_weight, np.float32)}
        return out | (self.traits.to_arrays() if self.traits is not None else {})

    def with_traits(self, table: "TraitTable | None") -> "StyleBank":
        """This bank with ``table`` as its trait table (None: without one)."""
        return StyleBank(self.proj, self.f_p, self.mu, self.sigma, self.styles, self.label, self.text_weight, table)

    @classmethod
    def from_arrays(cls, d) -> "StyleBank":
        keys = set(d.keys()) if hasattr(d, "keys") else set(d)
        return cls(d["proj"], d["f_p"], d["mu"], d["sigma"], tuple(str(s) for s in d["styles"]),
                   d["label"] if "label" in keys else None,
                   float(d["text_weight"]) if "text_weight" in keys else 0.0,
                   TraitTable.from_arrays(d))


# --------------------------------------------------------------------------- reading
#: the arrays of a bank file (``StyleBank.to_arrays``) -> their number of dimensions;
#: the first five are required
BANK_ARRAYS: dict[str, int] = {"proj": 2, "f_p": 2, "mu": 2, "sigma": 2, "styles": 1, "label": 2, "text_weight": 0,
                               **TRAIT_ARRAYS}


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
    rows, trows, total = {}, {}, 0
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
        text = key in ("styles", "trait_styles", "trait_contents")
        if dtype.hasobject or dtype.kind != ("U" if text else "f") or len(shape) != ndim:
            raise BundleError(path, f"style bank: {key} must be {ndim}-d {'text' if text else 'floats'}, "
                                    f"got {len(shape)}-d {dtype}")
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize if all(0 <= s < 2**40 for s in shape) else -1
        total += max(nbytes, 0)
        if nbytes < 0 or nbytes > members[key].file_size - header or total > limits.MAX_INPUT_BYTES:
            raise BundleError(path, f"style bank: {key} declares shape {shape} of {dtype}, more than the file holds "
                                    f"or the limit of {limits.MAX_INPUT_BYTES} bytes")
        if ndim:
            (trows if key in TRAIT_ARRAYS else rows)[key] = shape[0]
        if ndim == 2 and not 1 <= shape[1] <= limits.MAX_BUNDLE_DIM:
            raise BundleError(path, f"style bank: {key} has {shape[1]} columns, outside 1..{limits.MAX_BUNDLE_DIM}")
    n = rows["proj"]
    if not 1 <= n <= limits.MAX_BANK_ENTRIES:
        raise BundleError(path, f"style bank: {n} entries is outside 1..{limits.MAX_BANK_ENTRIES} "
                                f"($MOTIONS_MAX_BANK_ENTRIES)")
    odd = {k: r for k, r in rows.items() if r != n}
    if odd:
        raise BundleError(path, f"style bank: proj has {n} rows but {odd}")
    m = {k: r for k, r in trows.items() if k != "trait_scale"}
    if len(set(m.values())) > 1 or any(not 1 <= r <= limits.MAX_BANK_ENTRIES for r in m.values()):
        raise BundleError(path, f"style bank: the trait table's arrays disagree in rows or exceed "
                                f"{limits.MAX_BANK_ENTRIES}: {m}")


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
