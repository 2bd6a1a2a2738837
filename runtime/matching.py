"""The matching engine: stylized variations of a character that has no trained bundle, in
seconds and torch-free.

GenMM (Li et al., SIGGRAPH 2023, "Example-based Motion Synthesis via Generative Motion
Matching"), implemented from the paper's description: a training-free baseline that makes
new motion out of one example by multi-scale patch nearest-neighbour matching and blending.

    example features X (F, D)  ──► pyramid X_1 .. X_S (linear resampling in time,
                                    coarsest ≈ ``coarse_patches`` × ``patch_size`` frames,
                                    each level 1 / ``pyr_factor`` longer)
    Z_1 = (1 − noise) · resample(X_1 or the guide, T_1) + noise · N(0, 1)
                                    (the random initial guess: pure noise by default)
    per level s:  Z_s = resample(Z_{s-1}, T_s);  ``steps`` times:
        match:  every patch of Z_s (``patch_size`` consecutive frames, stride 1) picks its
                nearest example patch under the normalised distance
                    D̃_ij = D_ij / (alpha + min_k D_kj)                  (paper Eq. 2)
                (D = mean squared difference of the flattened patches; the denominator is
                the completeness term: an example patch that no synthesised patch is near
                yet looks closer, so every part of the example gets used)
        blend:  every frame = the mean of the matched patches' values that cover it
    → Z_S (T, D)

It works on the character's *normalised* features (``motions_runtime.features``:
6-D joint rotations and the root's vx, vz, y, standardised per channel by
:class:`~motions_runtime.features.NormStats`), so every channel weighs the same in the
patch distance. ``genmm_generate`` is the algorithm on feature arrays; ``genmm_clips``
runs it on ``Motion`` clips.

Harmonisation (how the evaluation's "GenMM" baseline takes a style prompt, the patch
analogue of SinMDM's ILVR): with a ``guide`` the coarsest level starts from the guide
(the character's source clip) instead of the example, so the output keeps the guide's
coarse timing and is made of the example's (the style motion's) patches.

The engine (``motions-runtime stylize`` when no bundle fits the character, or with
``--engine matching``; :func:`matching_motions`):

1. the example: one clip of the character (:func:`pick_clip`: ``clip`` by name, else the
   first whose name says walk, run, trot, flight or fly, else the longest), resampled to
   ``CANONICAL_FPS``;
2. the prompt → a style profile of ``char_styles.PROFILES`` (:func:`prompt_style`): the
   prompt goes through the very prompt encoding of a bundle (``prompt_encoding.PromptEncoder``:
   text, image and video through the shipped encoders, motion through the style encoder)
   and the lookup in the style bank of a shipped bundle whose every style has a profile
   (:func:`style_bank_bundle`: the permissive bank); the heaviest style of the lookup
   (``LookupReport.styles[0]``) is the profile; a motion prompt, with a bank that has a
   trait table (the non-commercial bundles') and a biped character, carries its own
   measured traits instead: the profile fitted so that the clip changes as the prompt
   differs from the normal takes (:func:`prompt_style`, ``style_profiles.transfer_profile``);
3. the profile is applied to the example in the character's own body parts
   (``char_styles.stylize_character`` at intensity ``alpha``), once;
4. GenMM makes ``variations`` clips of ``frames`` frames of the styled example, variation
   ``i`` seeded by ``np.random.default_rng([seed, i])``, keeping every joint translation
   the clip animates (``FeatureLayout.for_motion``), with patches of ``MATCHING_PATCH_SIZE``
   frames (the example's length when it is shorter), the example's gait phase as two more
   channels (``PHASE_WEIGHT``) and a looping example played ``LOOP_TILES`` times, so that
   patches join in step (``genmm_clips``);
5. the caller plants the feet (``footplant.finish_clip``), as for sampled clips.

numpy only (no torch); one clip of a few hundred frames takes well under a second on one
core (docs/evaluation.md, "GenMM on its own"; "Matching engine (no training)" there times the
whole engine on every bundled character: 0.2-0.8 s per clip on 2026-12-22).
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from motions_runtime.errors import MotionsError
from motions_runtime.spec import CANONICAL_FPS, MIN_FRAMES
from motions_runtime.features import (FeatureLayout, NormStats, character_length, features_to_motion,
                                      motion_to_features)
from motions_runtime.motion import Motion

log = logging.getLogger(__name__)

__all__ = ["CLIP_WORDS", "ENGINES", "GenMMError", "MEASURED_STYLE", "MOTION_TRAITS", "MatchingStyle", "gait_phase",
           "genmm_clips", "genmm_generate", "is_loop", "match_and_blend", "transfer_style",
           "matching_motions", "nearest_patch_distance", "pick_clip", "prompt_style", "pyramid_lengths",
           "resample_time", "style_bank_bundle"]

#: the paper's settings
PATCH_SIZE = 11
#: The matching engine's patch (frames at 30 fps), wider than the paper's 11: measured
#: 2026-12-21 on GenMM variations (8 seeds, 2x the clip, feet planted) of six clips, the
#: cycle's tempo over the source's was 0.75-1.19 with 11 frames, 0.95-1.11 with 15 (horse,
#: wolf, elephant, Wuson) and the canonical human's cadence 1.60 / 1.85 steps/s against its
#: 1.82, the seeds as far apart (mean rotation difference 0.029-0.052 either way). Fewer
#: joins, fewer hitches; docs/notebook.md, 2026-12-21.
MATCHING_PATCH_SIZE = 15
#: The matching engine's other settings (the GenMM baseline keeps the paper's): a gait
#: phase channel of this weight (:func:`gait_phase`; the sum of its two channels' squared
#: weights is ``PHASE_WEIGHT**2`` times the mean feature channel's, × D), a coarsest level of
#: this many patches, and the completeness weight. Measured 2026-12-22 (docs/notebook.md,
#: "the matching engine's hitches"): on the canonical human's 240-frame walk, 16 seeds of
#: twice its length, steps held for more than 1.5x the source's step interval (or cut to
#: under half) went from 2.75 per clip to 0.06 and the cadence's spread over seeds from
#: 0.20 to 0.08 steps/s; the seeds as far apart.
PHASE_WEIGHT = 2.0
MATCHING_COARSE_PATCHES = 3.0
MATCHING_ALPHA = 0.1
#: A clip whose seam (last frame -> first, ``looping.seam_ratios``) moves at most this many
#: mean steps is matched as a loop: the example is tiled ``LOOP_TILES`` times, so the patches
#: that run over the seam exist in it (0 A.D.'s cycles are one stride long: 49 frames hold
#: 35 patches of 15 frames and none across the seam, so every seed hitched).
LOOP_SEAM_RATIO = 3.0
LOOP_TILES = 3
ALPHA = 0.01
STEPS = 3
PYR_FACTOR = 0.75
COARSE_PATCHES = 5.0


class GenMMError(MotionsError):
    """GenMM cannot run on these inputs."""


def pyramid_lengths(length: int, coarse_ratio: float, pyr_factor: float = PYR_FACTOR) -> list[int]:
    """Lengths of the temporal pyramid, coarsest first, ending at ``length``: the coarsest
    is ``round(length · coarse_ratio)``, each next one ``1 / pyr_factor`` times longer
    (at least one frame more). ``coarse_ratio >= 1`` gives the single level ``[length]``."""
    if not 0.0 < pyr_factor < 1.0:
        raise GenMMError(f"pyr_factor must be in (0, 1), got {pyr_factor}")
    lengths = [max(1, int(round(length * min(coarse_ratio, 1.0))))]
    while lengths[-1] < length:
        lengths.append(max(lengths[-1] + 1, int(round(lengths[-1] / pyr_factor))))
    lengths[-1] = length
    return lengths


def resample_time(x: np.ndarray, length: int) -> np.ndarray:
    """Linear resampling of (F, D) along time to (length, D); first and last frames are kept
    (align-corners)."""
    f = x.shape[0]
    if length == f:
        return x.copy()
    if f == 1:
        return np.repeat(x, length, axis=0)
    pos = np.linspace(0.0, f - 1, length)
    i0 = np.minimum(np.floor(pos).astype(int), f - 2)
    w = (pos - i0)[:, None]
    return x[i0] * (1.0 - w) + x[i0 + 1] * w


def _patches(x: np.ndarray, p: int) -> np.ndarray:
    """(F, D) → (F - p + 1, p · D): every window of ``p`` frames, flattened."""
    win = np.lib.stride_tricks.sliding_window_view(x, p, axis=0)     # (F-p+1, D, p)
    return np.ascontiguousarray(win.transpose(0, 2, 1)).reshape(win.shape[0], -1)


def _sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean squared difference between rows of a (n1, d) and b (n2, d) → (n1, n2)."""
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.maximum(d, 0.0) / a.shape[1]


def match_and_blend(z: np.ndarray, example_patches: np.ndarray, patch_size: int, alpha: float) -> np.ndarray:
    """One match-and-blend step (module docstring): (T, D) → (T, D)."""
    t, d = z.shape
    dist = _sq_dist(_patches(z, patch_size), example_patches)          # (T-p+1, N)
    nn = np.argmin(dist / (alpha + dist.min(axis=0, keepdims=True)), axis=1)
    chosen = example_patches[nn].reshape(len(nn), patch_size, d)       # (T-p+1, p, D)
    out = np.zeros_like(z)
    count = np.zeros((t, 1))
    for k in range(patch_size):                                         # patch i covers frames i..i+p-1
        out[k:k + len(nn)] += chosen[:, k]
        count[k:k + len(nn)] += 1.0
    return out / count


def genmm_generate(source_feats: np.ndarray, frames: int, rng: np.random.Generator, *,
                   patch_size: int = PATCH_SIZE, alpha: float = ALPHA, steps: int = STEPS,
                   pyr_factor: float = PYR_FACTOR, coarse_patches: float = COARSE_PATCHES,
                   noise: float = 1.0, levels: int | None = None,
                   guide: np.ndarray | None = None) -> np.ndarray:
    """GenMM synthesis (module docstring) of ``frames`` frames from one example.

    Args:
        source_feats: (F, D) example features, normalised (about unit scale per channel).
        frames: T, the output length (>= ``patch_size``).
        rng: the random initial guess's generator (the only randomness).
        patch_size: frames per patch (paper: 11; odd or even both work).
        alpha: the completeness weight of the normalised distance (paper: 0.01).
        steps: match-and-blend iterations per pyramid level (paper: 3).
        pyr_factor: length ratio between consecutive levels (paper: 0.75).
        coarse_patches: the coarsest example level is this many patches long (paper: 5);
            an example shorter than that has one level.
        noise: the coarsest initial guess is ``(1 - noise) · start + noise · N(0, 1)``, where
            ``start`` is the coarsest example (or the guide) stretched to the output's
            coarsest length: 1 (default) is the paper's random initial guess (unit noise is
            the scale of normalised features), 0 a deterministic start.
        levels: keep only the finest ``levels`` pyramid levels (None: all; 1: full
            resolution only).
        guide: optional (G, D) features (same normalisation) that the coarsest level starts
            from instead of the example (harmonisation).

    Returns:
        (frames, D) float64 features in the example's normalisation.

    Raises:
        GenMMError: the example or the output is shorter than a patch, or bad settings.
    """
    x = np.asarray(source_feats, np.float64)
    if x.ndim != 2 or not np.all(np.isfinite(x)):
        raise GenMMError(f"GenMM: source features must be a finite (F, D) array, got shape {x.shape}")
    if patch_size < 1 or x.shape[0] < patch_size or frames < patch_size:
        raise GenMMError(f"GenMM: the example ({x.shape[0]} frames) and the output ({frames}) must be at least "
                         f"one patch ({patch_size} frames) long")
    if not (alpha > 0 and steps >= 1 and 0.0 <= noise <= 1.0):
        raise GenMMError(f"GenMM: need alpha > 0, steps >= 1, noise in [0, 1]; got {alpha}, {steps}, {noise}")
    f = x.shape[0]
    src_len = pyramid_lengths(f, coarse_patches * patch_size / f, pyr_factor)
    if levels is not None:
        if levels < 1:
            raise GenMMError(f"GenMM: levels must be >= 1, got {levels}")
        src_len = src_len[-levels:]
    syn_len = [max(patch_size, int(round(frames * n / f))) for n in src_len[:-1]] + [frames]
    example_patches = [_patches(resample_time(x, n), patch_size) for n in src_len]
    if guide is None:
        z = resample_time(resample_time(x, src_len[0]), syn_len[0])     # the coarsest example, stretched
    else:
        g = np.asarray(guide, np.float64)
        if g.ndim != 2 or g.shape[1] != x.shape[1] or g.shape[0] < 2 or not np.all(np.isfinite(g)):
            raise GenMMError(f"GenMM: the guide must be a finite (G >= 2, {x.shape[1]}) array, got {g.shape}")
        z = resample_time(g, syn_len[0])
    if noise > 0:
        z = (1.0 - noise) * z + noise * rng.standard_normal(z.shape)
    for lvl, (n_syn, patches) in enumerate(zip(syn_len, example_patches)):
        if lvl > 0:
            z = resample_time(z, n_syn)
        for _ in range(steps):
            z = match_and_blend(z, patches, patch_size, alpha)
    log.debug("GenMM: example levels %s, output levels %s", src_len, syn_len)
    return z


def nearest_patch_distance(generated: np.ndarray, source: np.ndarray, patch_size: int = PATCH_SIZE) -> float:
    """Mean over the generated clip's patches of the mean squared difference to the nearest
    source patch, (T, D) and (F, D) features: 0 when every patch is copied from the source."""
    return float(_sq_dist(_patches(np.asarray(generated, np.float64), patch_size),
                          _patches(np.asarray(source, np.float64), patch_size)).min(axis=1).mean())


def gait_phase(feats: np.ndarray, period: float) -> np.ndarray:
    """(F, 2) cos and sin of the clip's cycle phase, from its normalised features (F, D):
    of the clip's first six principal components, the one with the most power between 0.5
    and 1.6 cycles per ``period`` frames, band-passed there, and the angle of its analytic
    signal (FFT, negative frequencies dropped). Any skeleton: it needs no feet, only a
    rhythm (``char_styles.gait_period``)."""
    x = np.asarray(feats, np.float64)
    x = x - x.mean(axis=0)
    f = x.shape[0]
    vt = np.linalg.svd(x, full_matrices=False)[2][:6]
    spec = np.fft.fft(x @ vt.T, axis=0)                                 # (F, <=6)
    freq = np.fft.fftfreq(f)
    band = (np.abs(freq) > 0.5 / period) & (np.abs(freq) < 1.6 / period)
    k = int(np.argmax((np.abs(spec[band]) ** 2).sum(axis=0))) if band.any() else 0
    one_sided = np.where((freq > 0.5 / period) & (freq < 1.6 / period), 2.0, 0.0)
    ph = np.angle(np.fft.ifft(spec[:, k] * one_sided))
    return np.stack([np.cos(ph), np.sin(ph)], axis=1)


def is_loop(motion: Motion) -> bool:
    """Whether ``motion`` plays as a loop: its seam (last frame -> first) moves at most
    :data:`LOOP_SEAM_RATIO` mean steps (``looping.seam_ratios`` of ``looping.loop_poses``)."""
    from motions_runtime.looping import loop_poses, seam_ratios

    return motion.num_frames >= 4 and seam_ratios(loop_poses(motion))["pose_ratio"] <= LOOP_SEAM_RATIO


def _tiled(feats: np.ndarray, tiles: int, root: slice) -> np.ndarray:
    """A loop's (normalised) features played ``tiles`` times: the root displacement across
    the seam (frame 0's after a roll, or a repeat's first, which ``motion_to_features``
    does not have) is the mean of its two neighbours'."""
    rep = np.array(feats)
    rep[0, root] = 0.5 * (feats[1, root] + feats[-1, root])
    return np.concatenate([rep] * tiles, axis=0)


def genmm_clips(example: Motion, frames: int, variations: int, seed: int, *, guide: Motion | None = None,
                fps: float = CANONICAL_FPS, layout: FeatureLayout | None = None,
                start_xz: Sequence[float] = (0.0, 0.0), names: Sequence[str] | None = None,
                phase_weight: float = 0.0, loop: bool = False, **kw) -> list[Motion]:
    """``variations`` GenMM clips of ``frames`` frames at ``fps`` on the example's skeleton.

    Features: ``motion_to_features`` in character lengths with ``layout`` (None: rotations
    and root only; ``FeatureLayout.for_motion(example)`` keeps the joint translations the
    example animates), normalised by :class:`NormStats` fitted on the example (and the
    ``guide``, a clip on the same skeleton, when given). Seed ``i`` of the variations uses
    ``np.random.default_rng([seed, i])``. The root starts at ``start_xz`` (world x, z, file
    units). ``names``: the clips' names (default ``genmm-<i>``). ``kw`` goes to
    :func:`genmm_generate`.

    The matching engine's two additions (the paper's GenMM has neither; both off by
    default): ``loop`` matches a looping example as the loop played :data:`LOOP_TILES`
    times; ``phase_weight`` > 0 appends the example's cycle phase (:func:`gait_phase`, when
    ``char_styles.gait_period`` finds a cycle shorter than the clip or the clip loops) as
    two channels of that weight, so that patches join where their phases agree; the
    channels are dropped from the output.
    """
    from motions_runtime.char_styles import gait_period

    sk = example.skeleton
    if guide is not None and guide.skeleton.num_joints != sk.num_joints:
        raise GenMMError(f"GenMM: the guide has {guide.skeleton.num_joints} joints, the example {sk.num_joints}")
    if names is not None and len(names) != variations:
        raise GenMMError(f"GenMM: {len(names)} names for {variations} variations")
    unit = character_length(sk)
    ex = example.resample(fps)
    feats = motion_to_features(ex, unit, layout)
    g = None if guide is None else motion_to_features(guide.resample(fps), unit, layout)
    stats = NormStats.fit([feats] + ([g] if g is not None else []))
    xn = stats.normalize(feats)
    gn = None if g is None else stats.normalize(g)
    d = xn.shape[1]
    period = gait_period(ex)
    if phase_weight > 0 and gn is None and (loop or period < ex.num_frames):
        phase = gait_phase(xn, min(period, ex.num_frames))
        xn = np.concatenate([xn, phase_weight * np.sqrt(d / 2.0) * phase], axis=1)
    r0 = 6 * sk.num_joints
    out = []
    for i in range(variations):
        rng = np.random.default_rng([seed, i])
        x = xn
        if loop:
            # a loop has no first frame: each variation plays it from its own (seeded) one,
            # else GenMM's completeness term draws every seed to the same copy of the tiles
            x = _tiled(np.roll(xn, -int(rng.integers(len(xn))), axis=0), LOOP_TILES, slice(r0, r0 + 2))
        z = genmm_generate(x, frames, rng, guide=gn, **kw)[:, :d]
        out.append(features_to_motion(stats.denormalize(z), sk, fps, unit, start_xz=start_xz, layout=layout,
                                      name=f"genmm-{i}" if names is None else names[i]))
    return out


# --------------------------------------------------------------------------- the engine
#: the two ways ``motions-runtime stylize`` makes clips: a trained bundle's denoiser, or this module
ENGINES = ("matching", "diffusion")

#: what :func:`pick_clip` looks for in clip names, in this order (a locomotion cycle first)
CLIP_WORDS = ("walk", "run", "trot", "flight", "fly")


def pick_clip(animations: dict[str, Motion], clip: str | None = None, where: str | os.PathLike | None = None
              ) -> Motion:
    """The clip the engine varies: ``animations[clip]``, else the first clip (in file
    order) whose name holds a word of ``CLIP_WORDS`` (earlier words first), else the longest;
    clips shorter than ``MIN_FRAMES`` are never picked by default.

    Raises:
        GenMMError: naming ``where`` (the character file): no such clip (the message lists
            the clips), or no clip of at least ``MIN_FRAMES`` frames.
    """
    at = f"{os.fspath(where)}: " if where is not None else ""
    if clip is not None:
        if clip not in animations:
            raise GenMMError(f"{at}no animation {clip!r}; the file has {sorted(animations)}")
        m = animations[clip]
        if m.num_frames < MIN_FRAMES:
            raise GenMMError(f"{at}animation {clip!r} has {m.num_frames} frames; the matching engine needs at least "
                             f"{MIN_FRAMES}")
        return m
    usable = {n: m for n, m in animations.items() if m.num_frames >= MIN_FRAMES}
    if not usable:
        raise GenMMError(f"{at}no animation of at least {MIN_FRAMES} frames to vary "
                         f"(the file has {({n: m.num_frames for n, m in animations.items()})})")
    for word in CLIP_WORDS:
        for n, m in usable.items():
            if word in re.sub(r"[^a-z]+", " ", n.lower()):
                return m
    return max(usable.values(), key=lambda m: m.num_frames)


def style_bank_bundle(dirs: Sequence[str | os.PathLike] | None = None) -> Path:
    """The bundle whose style bank maps prompts to profiles: the first of
    ``stylize.list_bundles(dirs)`` (default: ``$MOTIONS_MODELS``, then the shipped bundles)
    whose bank's every style has a profile in ``char_styles.PROFILES`` (the permissive
    bank of the operator styles; a bank with real styles has none).

    Raises:
        GenMMError: no such bundle (the message names the folders searched).
    """
    from motions_runtime.char_styles import PROFILES
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.style_bank import read_bank_arrays
    from motions_runtime.stylize import bundle_search_dirs, list_bundles

    for p in list_bundles(dirs):
        try:
            m = load_bundle_manifest(p)
            styles = {str(s) for s in read_bank_arrays(m.file(m.style_bank["file"]))["styles"]}
        except MotionsError as e:
            log.warning("%s: skipped as a style bank (%s)", p, e)
            continue
        if styles and styles <= set(PROFILES):
            return p
    where = ", ".join(str(d) for d in (bundle_search_dirs() if dirs is None else dirs))
    raise GenMMError(f"no bundle with a style bank of the operator styles in {where} (the shipped bundles have one; "
                     f"reinstall the package or set $MOTIONS_MODELS)")


#: the real styles' neutral class (``style_library.REAL_STYLES``): no profile, the clip as it is
NEUTRAL_REAL_STYLE = "normal"


@dataclass(frozen=True)
class MatchingStyle:
    """What a prompt became for the matching engine: ``style`` (a key of
    ``char_styles.PROFILES``), the prompt's :class:`~motions_runtime.prompt_encoding.StyleCode`
    (its ``report`` lists the styles the lookup reached) and ``bank`` (the bundle whose
    bank and encoders were used)."""

    style: str
    code: object  # prompt_encoding.StyleCode
    bank: Path
    profile: object = None  # char_styles.StyleProfile from the bank's style_profiles.json, or None: PROFILES[style]
    transfer: object = None  # style_profiles.TraitTransfer: a motion prompt's own traits, carried over


#: How the matching engine turns a motion prompt into a profile (``stylize --motion-traits``):
#: "transfer" fits one to the prompt's own measured traits against the normal takes of the
#: bank's trait table, on the character's clip (``style_profiles.transfer_profile``), where the
#: bank has a table and the character is a biped; "nearest" takes the profile of the style
#: the lookup reached (the labelled style the traits recognise, else the style encoder's).
MOTION_TRAITS = ("transfer", "nearest")
#: the profile name of a transferred motion prompt
MEASURED_STYLE = "measured"


def prompt_style(prompt, encoders_dir: str | os.PathLike | None = None, *, bank_dir: str | os.PathLike | None = None,
                 optimization=None, example: Motion | None = None, motion_traits: str = "transfer") -> MatchingStyle:
    """A prompt (``prompt_encoding.Prompt``: text, image, video or motion) → the profile
    the engine applies (module docstring, step 2).

    ``bank_dir``: the bundle whose bank to use (default :func:`style_bank_bundle`); it is
    verified (sha256 of every file) before any graph is loaded. ``example``: the character's
    clip; with ``motion_traits="transfer"`` (:data:`MOTION_TRAITS`) a motion prompt's own
    measured traits become the profile (:data:`MEASURED_STYLE`), fitted on it.

    Raises:
        GenMMError: the bank has a style without a profile, or no style at all was reached;
        BundleError / PromptError / FormatError from the encoding, naming the file.
    """
    from motions_runtime.bundle import verify_bundle
    from motions_runtime.char_styles import PROFILES
    from motions_runtime.onnx_session import Optimization
    from motions_runtime.prompt_encoding import PromptEncoder

    if motion_traits not in MOTION_TRAITS:
        raise GenMMError(f"motion_traits must be one of {list(MOTION_TRAITS)}, got {motion_traits!r}")
    path = Path(bank_dir) if bank_dir is not None else style_bank_bundle()
    manifest = verify_bundle(path)
    encoder = PromptEncoder(manifest, encoders_dir, optimization=Optimization.ALL if optimization is None else optimization)
    code = encoder.encode(prompt)
    if motion_traits == "transfer" and example is not None and code.traits is not None:
        carried = transfer_style(code, encoder.bank.traits, example, path)
        if carried is not None:
            return carried
    ranked = [s for s, _ in (code.report.styles if code.report is not None else ())]
    if not ranked:
        raise GenMMError(f"{path}: the prompt {prompt.describe()} reached no style of the bank")
    fitted = {}
    if manifest.style_bank.get("profiles"):  # a non-commercial bundle's fitted real profiles
        from motions_runtime.style_profiles import read_profiles

        fitted = read_profiles(manifest.file(manifest.style_bank["profiles"]))
    if ranked[0] == NEUTRAL_REAL_STYLE and ranked[0] not in fitted:   # the real normal: the clip's own style
        log.info("matching engine: %s -> the clip's own style (bank %s)", prompt.describe(), path)
        return MatchingStyle("neutral", code, path)
    if ranked[0] not in PROFILES and ranked[0] not in fitted:
        raise GenMMError(f"{path}: the bank's style {ranked[0]!r} has no character profile; profiles are "
                         f"{sorted(set(PROFILES) | set(fitted))}")
    log.info("matching engine: %s -> profile %r%s (bank %s)", prompt.describe(), ranked[0],
             " (fitted to real mocap)" if ranked[0] in fitted else "", path)
    return MatchingStyle(ranked[0], code, path, fitted.get(ranked[0]))


def transfer_style(code, table, example: Motion, bank: Path) -> MatchingStyle | None:
    """The :data:`MEASURED_STYLE` of a motion prompt's ``code`` (``prompt_encoding.StyleCode``
    with ``traits``) on ``example`` with ``table`` (``style_bank.TraitTable``) of the ``bank``
    bundle (:func:`prompt_style`), or None where
    its traits cannot be carried: no trait table in the bank, or a character that is not a
    biped (a quadruped's torso and hands are not a person's; the lookup's style stands)."""
    from motions_runtime.char_styles import character_frame
    from motions_runtime.style_profiles import transfer_profile

    if table is None:
        return None
    if character_frame(example.skeleton).standing_arms:
        log.info("matching engine: a motion prompt's traits are carried onto bipeds only; %r stands on its arms, "
                 "so the lookup's style is used", example.name)
        return None
    try:
        t = transfer_profile(code.traits, table, example.resample(CANONICAL_FPS))
    except MotionsError as e:
        log.info("matching engine: the motion prompt's traits are not carried over (%s)", e)
        return None
    log.info("matching engine: the motion prompt's traits against the normal %s takes: %s; fitted %s "
             "(residual %.2f SD)", t.content, t.describe(top=8), t.profile, t.residual)
    return MatchingStyle(MEASURED_STYLE, code, bank, t.profile, transfer=t)


def matching_motions(example: Motion, style: str, *, frames: int, variations: int, seed: int,
                     intensity: float = 1.0, names: Sequence[str] | None = None,
                     fps: float = CANONICAL_FPS, profile=None) -> list[Motion]:
    """Steps 3-4 of the module docstring: ``variations`` clips of ``frames`` frames at
    ``fps``, GenMM over ``example`` in ``style`` (``char_styles.PROFILES``, or ``profile``,
    a ``char_styles.StyleProfile`` such as one fitted to real mocap, named ``style``) at
    ``intensity`` in [0, 1] (0: the clip's own style).

    Args:
        example: the character's clip (any fps; at least ``MIN_FRAMES`` frames at ``fps``).
        frames: the output length (>= ``MIN_FRAMES``).
        seed: variation ``i`` uses ``np.random.default_rng([seed, i])``.

    Returns:
        Motions on ``example.skeleton`` (with its animated joint translations), the root
        starting where the example's does, not yet foot-planted.

    Raises:
        GenMMError: a clip or an output too short; MotionsError: an unknown style or a bad
        intensity (``char_styles.stylize_character``).
    """
    from motions_runtime.char_styles import stylize_character

    if frames < MIN_FRAMES:
        raise GenMMError(f"the matching engine needs at least {MIN_FRAMES} frames, got {frames}")
    src = example.resample(fps)
    if src.num_frames < MIN_FRAMES:
        raise GenMMError(f"clip {example.name!r} has {src.num_frames} frames at {fps:g} fps; the matching engine needs "
                         f"at least {MIN_FRAMES}")
    styled = stylize_character(src, style, intensity, profile=profile)   # (F', J, 4): tempo may change F'
    patch = min(MATCHING_PATCH_SIZE, styled.num_frames, frames)
    world = styled.root_pos[0] @ styled.skeleton.base[:3, :3].T + styled.skeleton.base[:3, 3]
    return genmm_clips(styled, frames, variations, seed, fps=fps, layout=FeatureLayout.for_motion(styled),
                       start_xz=(float(world[0]), float(world[2])), names=names, patch_size=patch,
                       phase_weight=PHASE_WEIGHT, loop=is_loop(src), alpha=MATCHING_ALPHA,
                       coarse_patches=MATCHING_COARSE_PATCHES)
