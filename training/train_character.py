"""Stage 2: train one character's topology-shifted stylization diffusion (TSD) model from a
single clip (paper §3.3, Eq. 8-11), with the pre-trained E, D and τΩ frozen.

Per step: a random crop of the clip, temporally resized ×0.75-1.25 (DESIGN §7), is noised
to a random step s of the 1000-step cosine schedule; the model predicts x̂0 (content
branch) and x̂0ᵖ (AdaIN-stylised branch) for a style prompt drawn from the prompt bank
(as a motion, or as a text turned into (f_p, μ, σ) by the bank, at random):

- L_con = ‖x0 − x̂0‖²                                            (Eq. 8)
- L_eng = ‖group(interp(x^p)) − group(x̂0ᵖ)‖²                     (Eq. 9)
  over the five body parts (``motions_runtime.bodyparts``) of the per-joint 6-D rotation
  *deviations from the clip's temporal mean*: the rest poses of two different skeletons
  are not comparable, their motion energy is (our reading of "motion energy").
- L_sty = ‖f_p − E(linear(f_xΩ^styled))‖²                         (Eq. 10)
- L = L_con + ν_eng L_eng + ν_sty L_sty, ν_eng = 1, ν_sty = 10     (Eq. 11)

That is ``style_target="paper"``. The default, ``"body_parts"`` (ours, since commit 51a483b),
trains the stylised branch on the source restyled in the character's own body parts, with style
dropout: L = L_con on both branches + ν_amp L_amp (``amplitude_loss``) + ν_foot L_foot
(``FootLoss``: planted feet move as the target's do), with the root's channels weighed
×``root_weight`` in the x0-MSE so that the term does not hold the root's travel back
(docs/training.md, "Why α = 1 was static", "Feet that stay planted").

The run directory holds ``config.json``, ``checkpoint.safetensors`` (latest, with the
optimiser in ``optimizer.pt``), ``model.safetensors`` (EMA weights), ``prompts.npz``
(the prompt bank) and ``log.jsonl``. Both checkpoints carry the character's
:class:`~motions_runtime.spec.CharacterSpec` (format ``motions-tsd/2``; the committed
``motions-tsd/1`` runs are read by ``spec.spec_from_legacy_extra``). The loop's
machinery (noising, optimiser step, EMA, budget, run writer, torchrun) is
:mod:`motions_training.loop`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from motions_runtime import diffusion as dif
from motions_runtime.bodyparts import body_parts
from motions_runtime.canonical import canonical_skeleton
from motions_runtime.contacts import foot_contacts, ground_joints
from motions_runtime.errors import MotionsError
from motions_runtime.features import (FeatureLayout, NormStats, character_length, features_to_motion,
                                      motion_to_features)
from motions_runtime.fileio import atomic_path
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton
from motions_runtime.spec import CANONICAL_FPS, MIN_FRAMES, CharacterSpec, SpecError, spec_from_legacy_extra
from motions_runtime.style_bank import StyleBank

from motions_training import loop as L
from motions_training.style_model import StyleModel, load_checkpoint, style_norm
from motions_training.tsd_model import TSDConfig, TSDModel, tsd_config

log = logging.getLogger(__name__)


#: Fields added to CharacterTrainConfig after runs were saved without them, with the value
#: that reproduces how such a run was trained (``--resume`` of an older run): the swing
#: term, the velocity term and wrapping crops (commit b56380b, 2026-12-17), the stance-foot term
#: (commit 0516002, 2026-12-18), the root weight and the foot term's two options (commit 572fee9,
#: 2026-12-18). A run saved before commit 51a483b (2026-12-17) also lacks the fields it added (the
#: style target, style dropout, ...): it is refused.
LEGACY_TRAIN_FIELDS: dict[str, object] = {
    "nu_amp": 0.0, "nu_vel": 0.0, "cyclic": False, "nu_foot": 0.0,
    "root_weight": 1.0, "foot_weighting": "uniform", "foot_grad": "all", "style_set": "operators",
    "qna_window": None, "qna_blocks": None, "max_cpu_minutes": None, "snapshot_cpu_minutes": (),
}


@dataclass(frozen=True)
class CharacterTrainConfig:
    """Optimisation settings of stage 2 (saved in the run's config.json)."""

    model: str = "cpu"               # a preset of tsd_model.TSD_PRESETS
    steps: int = 6000                # the default preset: ~9 CPU-minutes for a 37-joint character (commit 7de8605)
    batch: int = 8
    crop: int = 96                   # frames per training crop (the clip if shorter)
    lr: float = 3e-4
    weight_decay: float = 0.0
    warmup: int = 100
    ema: float = 0.995
    nu_eng: float = 1.0              # paper
    nu_sty: float = 10.0             # paper
    nu_tr: float = 1000.0            # ours: L_tr, the style's posture shift carried to the body parts (0 = paper)
    resize_min: float = 0.75
    resize_max: float = 1.25
    text_prompt_prob: float = 0.5
    fps: float | None = None         # training frame rate; None: CANONICAL_FPS, or fitted to the clip's cycle (model_fps)
    seed: int = 0
    use_tet: bool = True
    use_gcl: bool = True
    clip_style: bool = False
    # ours (since commit 51a483b): "body_parts" trains the stylised branch as a conditional
    # diffusion model on the source restyled in the character's own body parts (char_styles), with
    # style dropout for classifier-free guidance; "paper" = Eq. 8-11 (+ L_tr).
    style_target: str = "body_parts"
    p_uncond: float = 0.2            # body_parts: share of content-branch (α = 0) samples
    nu_amp: float = 3.0              # body_parts: weight of the swing-amplitude term (amplitude_loss; 0 = none)
    nu_vel: float = 0.0              # body_parts: weight of the frame-to-frame velocity term (MDM's L_vel)
    nu_foot: float = 1.0             # body_parts: weight of the stance-foot term (FootLoss; 0 = none)
    foot_weighting: str = "uniform"  # FootLoss per sample: "uniform" = 1, "signal" = × ᾱ_t (tried on 2026-12-18)
    foot_grad: str = "all"           # FootLoss reaches: "all" = the root too, "joints" = the rotations only (tried on 2026-12-18)
    root_weight: float = 10.0        # body_parts: x0-MSE weight of each root channel (vx, vz, y) against one other (commit 572fee9)
    cyclic: bool | None = None       # crops wrap across the clip's seam (ClipSampler); None: when it loops
    style_cond: bool = True          # body_parts: the style also conditions the encoder and root net
    drop_path: float | None = 0.1    # QnA stochastic depth for CPU budgets (None = the preset's 0.5, SinMDM's)
    qna_window: int | None = None    # frames each QnA layer sees (odd; None = the preset's 3)
    qna_blocks: int | None = None    # QnA blocks (None = the preset's); receptive field 1 + blocks·(window - 1)
    absolute_time: bool = False      # ours: no absolute frame position in D or the decoder (True = paper)
    # "operators": every style's target is a hand-written profile (char_styles.PROFILES);
    # "real": the 7 real styles (style_library.REAL_STYLES) take profiles fitted to real
    # mocap (real_styles.real_profiles, CC BY-NC 4.0 data: a non-commercial model) and
    # replace the operators of the same meaning; the other operators keep theirs.
    style_set: str = "operators"
    checkpoint_every: int = 250
    log_every: int = 25
    max_minutes: float | None = None  # stop (and save) when the wall-clock budget is spent
    # stop (and save) when the loop's process CPU time (time.process_time, every thread) is spent
    max_cpu_minutes: float | None = None
    # also save the EMA weights as snap-cpu{M}.safetensors when the loop's CPU time passes M minutes
    snapshot_cpu_minutes: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "snapshot_cpu_minutes", tuple(float(m) for m in self.snapshot_cpu_minutes))
        if any(not (np.isfinite(m) and m > 0) for m in self.snapshot_cpu_minutes):
            raise MotionsError(f"snapshot_cpu_minutes must be positive numbers, got {list(self.snapshot_cpu_minutes)}")
        if self.max_cpu_minutes is not None and not (np.isfinite(self.max_cpu_minutes) and self.max_cpu_minutes > 0):
            raise MotionsError(f"max_cpu_minutes must be a positive number, got {self.max_cpu_minutes}")
        if self.style_set not in STYLE_SETS:
            raise MotionsError(f"style_set must be one of {STYLE_SETS}, got {self.style_set!r}")
        if self.style_target not in STYLE_TARGETS:
            raise MotionsError(f"style_target must be one of {STYLE_TARGETS}, got {self.style_target!r}")
        if not 0.0 <= self.p_uncond < 1.0:
            raise MotionsError(f"p_uncond must be in [0, 1), got {self.p_uncond}")
        if self.foot_weighting not in FOOT_WEIGHTINGS:
            raise MotionsError(f"foot_weighting must be one of {FOOT_WEIGHTINGS}, got {self.foot_weighting!r}")
        if not (np.isfinite(self.root_weight) and self.root_weight > 0):
            raise MotionsError(f"root_weight must be a positive number, got {self.root_weight}")
        if self.foot_grad not in FOOT_GRADS:
            raise MotionsError(f"foot_grad must be one of {FOOT_GRADS}, got {self.foot_grad!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "config.json train") -> "CharacterTrainConfig":
        """Every field, no other key (``loop.config_from_dict``), except the fields of
        :data:`LEGACY_TRAIN_FIELDS`, which a run saved before they existed lacks."""
        return L.config_from_dict(cls, d, where, legacy=LEGACY_TRAIN_FIELDS)

    def tsd_overrides(self, layout: FeatureLayout) -> dict:
        """The TSD config fields this run sets over the preset (``tsd_config``): the
        ablation switches, the style conditioning, the time code and the translated joints
        of ``layout`` (the one place the training settings reach the model config)."""
        over = dict(use_tet=self.use_tet, use_gcl=self.use_gcl, clip_style=self.clip_style,
                    style_cond=self.style_cond and self.style_target == "body_parts",
                    absolute_time=self.absolute_time, time_code=self.absolute_time, translated=layout.translated)
        qna = {k: v for k, v in (("drop_path", self.drop_path), ("window", self.qna_window),
                                 ("blocks", self.qna_blocks)) if v is not None}
        if qna:
            over["qna"] = qna
        return over


#: the stylised branch's training objectives (CharacterTrainConfig.style_target)
STYLE_TARGETS = ("body_parts", "paper")
#: where the styles' targets come from (CharacterTrainConfig.style_set)
STYLE_SETS = ("operators", "real")
#: how FootLoss weighs a sample by its noise level (CharacterTrainConfig.foot_weighting)
FOOT_WEIGHTINGS = ("signal", "uniform")
#: what FootLoss's gradient reaches (CharacterTrainConfig.foot_grad)
FOOT_GRADS = ("joints", "all")


class CharacterTrainError(MotionsError):
    """Stage 2 cannot start or continue."""


# ----------------------------------------------------------------------------- prompts
@dataclass
class PromptSet:
    """Style prompt motions (canonical, normalised for E) with their E outputs and texts."""

    x: np.ndarray              # (P, T, 147) normalised canonical features
    r6_dev: np.ndarray         # (P, T, 5, 6) body-part rotation deviations (Eq. 9 target)
    style: np.ndarray          # (P,) int
    styles: list[str]
    texts: list[str]           # training phrases
    text_style: np.ndarray     # (L,) int
    text_emb: np.ndarray       # (L, 384)
    bank: StyleBank

    def save(self, path: Path) -> None:
        with atomic_path(path, suffix=".tmp.npz") as tmp:
            np.savez_compressed(tmp, x=self.x, r6_dev=self.r6_dev, style=self.style, styles=np.array(self.styles),
                                texts=np.array(self.texts), text_style=self.text_style, text_emb=self.text_emb,
                                **{f"bank_{k}": v for k, v in self.bank.to_arrays().items()})

    @classmethod
    def load(cls, path: Path) -> "PromptSet":
        with np.load(path, allow_pickle=False) as z:
            bank = StyleBank.from_arrays({k[5:]: z[k] for k in z.files if k.startswith("bank_")})
            return cls(z["x"], z["r6_dev"], z["style"], [str(s) for s in z["styles"]], [str(s) for s in z["texts"]],
                       z["text_style"], z["text_emb"], bank)


def part_deviation(r6: np.ndarray | torch.Tensor, parts_matrix: np.ndarray | torch.Tensor):
    """(…, T, J, 6) rotations → (…, T, 5, 6) body-part means of the deviation from the
    temporal mean (the 'motion energy' compared by Eq. 9)."""
    dev = r6 - r6.mean(axis=-3, keepdims=True) if isinstance(r6, np.ndarray) else r6 - r6.mean(dim=-3, keepdim=True)
    if isinstance(dev, np.ndarray):
        return np.einsum("gj,...jd->...gd", parts_matrix, dev)
    return torch.einsum("gj,...jd->...gd", parts_matrix, dev)


#: weight of the style-phrase term in the bank's similarity (``StyleBank`` docstring)
BANK_TEXT_WEIGHT = 0.5


def style_label_embeddings(text_emb: np.ndarray, text_style: np.ndarray, num_styles: int) -> np.ndarray:
    """(S, 384): per style, the normalised mean embedding of its training phrases."""
    out = np.zeros((num_styles, text_emb.shape[1]), np.float32)
    for k in range(num_styles):
        if np.any(text_style == k):
            v = text_emb[text_style == k].mean(0)
            out[k] = v / max(float(np.linalg.norm(v)), 1e-8)
    return out


@torch.no_grad()
def build_prompt_set(style_model: StyleModel, style_stats: NormStats, sources: list[Motion], text_encoder,
                     *, window: int = 60, seed: int = 0, real_clips: list | tuple = ()) -> PromptSet:
    """Every style operator applied to ``sources`` (canonical motions), cut into windows,
    encoded by the frozen E; plus every training phrase of every style, embedded.

    ``real_clips``: real style clips, ``(canonical motion, content, style, source)`` tuples
    (``real_styles.real_style_clips``): their windows join the set as the real styles'
    prompts, and the operators those styles replace (``REAL_STYLES[..].replaces``) are
    left out."""
    from motions_training.style_library import (REAL_STYLES, build_style_library, real_style_samples,
                                                style_phrases)
    from motions_training.style_ops import STYLES

    replaced = {r.replaces for r in REAL_STYLES.values() if r.replaces} if real_clips else set()
    samples = build_style_library(sources, window=window, stride=window, intensities=(1.0,), seed=seed,
                                  styles=[n for n in STYLES if n not in replaced])
    if real_clips:
        samples += real_style_samples(real_clips, window=window, stride=window)
    if not samples:
        raise CharacterTrainError("no style prompt windows could be built from the prompt sources")
    styles = sorted({s.style for s in samples})
    sidx = {n: i for i, n in enumerate(styles)}
    feats = np.stack([motion_to_features(s.motion, 1.0) for s in samples])
    x = style_stats.normalize(feats).astype(np.float32)
    canon = body_parts(canonical_skeleton()).matrix()
    r6 = feats[..., :24 * 6].reshape(feats.shape[:2] + (24, 6))
    style_model.eval()
    f_p, _, mu, sigma = style_model.encoder(torch.from_numpy(x))
    proj = style_model.encoder.project_text(f_p)
    texts, tstyle = [], []
    for n in styles:
        for lab in style_phrases(n):
            texts.append(lab)
            tstyle.append(sidx[n])
    emb = np.asarray(text_encoder.encode_text(texts), np.float32)
    label = style_label_embeddings(emb, np.array(tstyle), len(styles))
    bank = StyleBank(proj.numpy(), f_p.numpy(), mu.numpy(), sigma.numpy(), tuple(s.style for s in samples),
                     label[[sidx[s.style] for s in samples]], BANK_TEXT_WEIGHT)
    return PromptSet(x, part_deviation(r6, canon).astype(np.float32), np.array([sidx[s.style] for s in samples]),
                     styles, texts, np.array(tstyle), emb, bank)


def default_prompt_sources(data_dir: Path) -> list[Motion]:
    """Canonical prompt sources from the bundled data: the DeepMimic walk and run, and the
    walker's forward walk, retargeted (the style library's operators act on these)."""
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.retarget import retarget_to_canonical

    dm = Path(data_dir) / "human" / "deepmimic"
    out = []
    for rel in ("humanoid3d_walk.txt", "humanoid3d_run.txt", "walker/0walk_forward.txt"):
        p = dm / rel
        if p.exists():
            out.append(retarget_to_canonical(read_deepmimic(p)).resample(CANONICAL_FPS).replace(name=p.stem))
    if not out:
        raise CharacterTrainError(f"no prompt source clips under {dm}")
    return out


# ----------------------------------------------------------------------------- data
class ClipSampler:
    """Random temporally-resized crops of the (normalised) source clip.

    ``cyclic``: the clip is a loop (:func:`clip_loops`), so a crop may start at any frame and
    run across the seam (last frame -> first) into the next cycle, as a game plays it. Without
    it a crop lies inside the clip: every crop starts within the first frames of a short clip
    and none holds the seam, so the model memorises how a clip starts and never learns how a
    cycle flows into the next (docs/training.md, "Crops that wrap")."""

    def __init__(self, x: np.ndarray, cfg, rng: np.random.Generator, cyclic: bool = False):
        self.x, self.cfg, self.rng, self.cyclic = x, cfg, rng, cyclic

    def crop_length(self) -> int:
        """Frames per crop: ``cfg.crop``, at most what the clip holds at the largest resize
        (the same for a cyclic clip, so wrapping costs nothing per step; crops longer than a
        cycle did no better, docs/training.md)."""
        return min(self.cfg.crop, int(self.x.shape[0] * self.cfg.resize_min))

    def batch(self, b: int) -> np.ndarray:
        return np.stack([self.crop(self.x, self.crop_length()) for _ in range(b)])

    def crop(self, x: np.ndarray, t: int) -> np.ndarray:
        """One random crop of ``t`` frames of clip ``x`` (F, D), resized ×resize_min..max."""
        n = x.shape[0]
        scale = self.rng.uniform(self.cfg.resize_min, self.cfg.resize_max)
        if self.cyclic:                       # frames n-1 -> 0 is a step like any other
            pos = self.rng.uniform(0, n) + np.arange(t) / scale
        else:
            span = min(n - 1, (t - 1) / scale)
            pos = self.rng.uniform(0, n - 1 - span) + np.arange(t) * (span / max(t - 1, 1))
        i0 = np.floor(pos).astype(int)
        w = (pos - i0)[:, None]
        i0, i1 = (i0 % n, (i0 + 1) % n) if self.cyclic else (i0, np.minimum(i0 + 1, n - 1))
        return (x[i0] * (1 - w) + x[i1] * w).astype(np.float32)


#: a clip loops when its seam (last frame -> first) jumps at most this many times its mean
#: frame-to-frame change (``metrics.loop_seam``'s pose ratio). The sample walks measure
#: 0.2-3.2 (0 A.D.'s cycles end a step or two short of their first key), a clip whose ends
#: are different poses measures tens.
LOOP_SEAM_RATIO = 4.0


def clip_loops(motion: Motion) -> bool:
    """Whether ``motion`` can be played as a cycle: its seam pose ratio is at most
    :data:`LOOP_SEAM_RATIO` (a last frame that repeats the first counts as a loop; the
    wrapped crops then hold that pose for one frame)."""
    from motions_training.metrics import loop_seam

    if motion.num_frames < 4:
        return False
    return bool(loop_seam(motion)["pose_ratio"] <= LOOP_SEAM_RATIO)


#: the range of cycle lengths (frames) the denoiser is fitted for. The QnA's receptive field
#: is 17 frames (8 blocks of 3-frame windows) and the crops 96: a cycle much longer than
#: that is generated as several short ones (the Wuson's 109-frame walk came out at 1.5-1.7×
#: its speed, with 3-4 swings per source swing), a much shorter one has too few frames per
#: swing. Measured in docs/training.md ("The training frame rate").
CYCLE_FRAMES = (24.0, 64.0)


def model_fps(motion: Motion, fps: float | None = None) -> float:
    """The frame rate a character is trained (and sampled) at: ``fps`` when given; else
    :data:`CANONICAL_FPS`, unless the clip's main cycle (``char_styles.gait_period`` at 30 fps)
    lies outside :data:`CYCLE_FRAMES`, when the rate is the whole number of fps that brings
    the cycle just inside the range (the Wuson's 109-frame walk: 17 fps, 62 frames; the
    chicken's 19-frame walk: 38 fps, 24 frames)."""
    if fps is not None:
        if not np.isfinite(fps) or fps <= 0:
            raise CharacterTrainError(f"fps must be a positive number, got {fps}")
        return float(fps)
    from motions_training.char_styles import gait_period

    period = gait_period(motion.resample(CANONICAL_FPS))
    lo, hi = CYCLE_FRAMES
    if period > hi:
        return float(max(1, int(np.floor(CANONICAL_FPS * hi / period))))
    if period < lo:
        return float(int(np.ceil(CANONICAL_FPS * lo / period)))
    return CANONICAL_FPS


def source_features(motion: Motion, fps: float) -> tuple[np.ndarray, float]:
    """Features (F, N·6+3+3·K) of the clip at ``fps`` (every channel it animates,
    ``FeatureLayout.for_motion``) and the length unit used."""
    m = motion.resample(fps)
    unit = character_length(m.skeleton)
    return motion_to_features(m, unit, FeatureLayout.for_motion(m)), unit


def styled_targets(motion: Motion, fps: float, unit: float, styles: list[str],
                   style_set: str = "operators") -> dict[str, np.ndarray]:
    """The stylised branch's targets: for each bank style with a character profile
    (``char_styles.PROFILES``), the source restyled in the character's body parts, as
    features (F_k, D) (not normalised). A canonical human gets the style library's own
    operator (``style_ops.apply_style``) instead of the profile. With ``style_set="real"``
    the real styles (``style_library.REAL_STYLES``) take the profiles fitted to real mocap
    (``real_styles.real_profiles``) on every skeleton, the canonical human included."""
    from motions_training.char_styles import PROFILES, character_frame, stylize_character

    from motions_runtime.canonical import CANONICAL_JOINTS
    from motions_training.style_ops import STYLES, apply_style

    real = {}
    if style_set == "real":
        from motions_training.real_styles import real_profiles

        real = real_profiles()
    m = motion.resample(fps)
    layout = FeatureLayout.for_motion(m)
    canonical = tuple(m.skeleton.names) == CANONICAL_JOINTS
    frame = character_frame(m.skeleton) if (real or not canonical) else None
    out = {}
    for name in styles:
        if style_set == "real" and name == "normal":   # a neutral prompt leaves the source as it is
            out[name] = motion_to_features(m, unit, layout)
        elif name in real:                     # a real style: its fitted profile, on any skeleton
            out[name] = motion_to_features(stylize_character(m, name, 1.0, frame, profile=real[name]), unit, layout)
        elif canonical and name in STYLES:     # a canonical human: the style library's own operator
            out[name] = motion_to_features(apply_style(m, name, 1.0), unit, layout)
        elif name in PROFILES and not canonical:
            st = stylize_character(m, name, 1.0, frame)
            out[name] = motion_to_features(st, unit, layout)
    log.info("style targets (%s): %s", style_set, ", ".join(f"{k} ({v.shape[0]} frames)" for k, v in out.items()))
    return out


# ----------------------------------------------------------------------------- loop
def clip_contacts(x: np.ndarray, stats: NormStats, skeleton: Skeleton, fps: float, unit: float,
                  layout: FeatureLayout, feet: tuple[int, ...]) -> np.ndarray:
    """Foot contacts (F, K) float32 (1 = in contact) of a normalised training clip (F, D):
    the one rule of ``motions_runtime.contacts.foot_contacts`` (the evaluation's foot skating
    counts by it), on the clip's joint rotations and root, without animated joint
    translations (as :class:`FootLoss`'s kinematics and the evaluation's samples)."""
    m = features_to_motion(stats.denormalize(x), skeleton, fps, unit, layout=layout)
    m = Motion(skeleton, m.local_rot, m.root_pos, fps)
    return foot_contacts(m, feet).astype(np.float32)


class FootLoss(torch.nn.Module):
    """The feet in stance move as the target's do (ours; MDM's foot-contact term, Tevet et
    al. 2023, in the form that agrees with the x0 objective).

    With d_k(t) the world displacement of foot k from frame t to t + 1 (the root's decoded
    travel plus the change of the foot's root-relative FK position, in character lengths per
    second) and c_k(t) the target crop's contact flags (:func:`clip_contacts`):

        w_k(t)  = c_k(t) · c_k(t+1)
        L_foot  = Σ w ‖d_k(x̂0) − d_k(x0)‖² / (3 Σ w)

    MDM asks a planted foot for zero velocity; a target whose own feet slide a little (the
    0 A.D. walks do, by the evaluation's measure) would then fight the x0-MSE, so ours asks
    for the target's velocity instead, which the x0-MSE's optimum already satisfies. The
    term ties the legs' swing to the root net's travel: the x0-MSE weighs them channel by
    channel, so a small error in each adds up to a foot that slides (docs/training.md, "Feet
    that stay planted").

    Which side gives way is ``root_detached`` (``CharacterTrainConfig.foot_grad``). With the
    gradient reaching the root too (the term as commit 0516002 added it), a model whose legs
    still swing short (early in training) satisfies the term by travelling less: the root's
    three channels are 3/D of the x0-MSE and the whole of this term's root share, so a run
    became a run on the spot (the protocol's human run, content branch: 0.86 against the
    source's 2.16 character lengths per second). Detached, the root's travel is the x0-MSE's
    and the legs must keep up with it, which at short budgets costs sliding and style
    (measured on 2026-12-18). The default keeps the gradient and weighs the root's channels
    ×``CharacterTrainConfig.root_weight`` in the x0-MSE instead (:func:`channel_mse`)."""

    def __init__(self, skeleton: Skeleton, length_unit: float, layout: FeatureLayout, feet: tuple[int, ...],
                 fps: float):
        super().__init__()
        from motions_training.torch_fk import SkeletonFK

        self.fk = SkeletonFK(skeleton, length_unit)
        self.layout, self.feet, self.fps = layout, list(feet), float(fps)
        base = np.eye(3) if skeleton.base is None else np.asarray(skeleton.base, np.float64)[:3, :3]
        self.register_buffer("base", torch.tensor(base, dtype=torch.float32), persistent=False)

    def displacements(self, feats: torch.Tensor, root_detached: bool = False) -> torch.Tensor:
        """(B, T, D) denormalised features → (B, T−1, K, 3) world foot displacements per
        second, in character lengths (the decoding of ``features_to_motion``);
        ``root_detached``: no gradient reaches the root channels."""
        lay = self.layout
        r6 = feats[..., lay.rot].unflatten(-1, (lay.num_joints, 6))                 # (B, T, N, 6)
        rel = self.fk(r6, torch.zeros(r6.shape[:-2] + (3,), dtype=r6.dtype), self.feet)   # (B, T, K, 3)
        rel = rel @ self.base.T                                                     # (B, T, K, 3) world axes
        root = feats[..., lay.root]                                                 # (B, T, 3): vx, vz, y
        root = root.detach() if root_detached else root
        d_root = torch.stack([root[:, 1:, 0], root[:, 1:, 2] - root[:, :-1, 2], root[:, 1:, 1]], dim=-1)
        return (rel[:, 1:] - rel[:, :-1] + d_root[:, :, None]) * self.fps            # (B, T-1, K, 3)

    def forward(self, pred: torch.Tensor, x0: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
                contact: torch.Tensor, weight: torch.Tensor | None = None, root_detached: bool = False
                ) -> torch.Tensor:
        """pred, x0 (B, T, D) normalised; contact (B, T, K) in [0, 1]; weight (B,) per
        sample (None = 1; the mean is over the stance frames, so a weight < 1 lowers the
        sample's share and does not renormalise); ``root_detached``: the gradient reaches
        the rotation channels only → scalar."""
        w = (contact[:, 1:] * contact[:, :-1])[..., None]                           # (B, T-1, K, 1)
        with torch.no_grad():
            target = self.displacements(x0 * std + mean)
        err = (self.displacements(pred * std + mean, root_detached) - target) ** 2
        per = w * err if weight is None else weight.view(-1, 1, 1, 1) * w * err
        return per.sum() / (3.0 * w.sum()).clamp_min(1.0)


def channel_mse(pred: torch.Tensor, x0: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """The x0-MSE with a weight per feature channel: Σ_c w_c (x̂0_c − x0_c)² / Σ_c w_c, the mean
    over the batch and frames (B, T, D); all weights 1 is ``F.mse_loss``
    (``CharacterTrainConfig.root_weight`` sets the root's three)."""
    return ((pred - x0) ** 2 * weight).sum(-1).mean() / weight.sum()


def amplitude_loss(pred: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
    """The swing's size and speed against the target's: per channel, the standard deviation
    over the crop's frames (B, T, D) of the x0-prediction and of its frame-to-frame change,
    each compared with the target's (mean squared difference). The x0-MSE alone lets an
    uncertain prediction shrink towards the crop's mean; the size term asks for the target's
    swing, and the speed term keeps the prediction from reaching it by swinging faster. The
    speed term is scaled by the target's size/speed ratio (no gradient), so both weigh
    relative errors alike."""
    size = F.mse_loss(pred.std(dim=1), x0.std(dim=1))
    dp, dx = pred[:, 1:] - pred[:, :-1], x0[:, 1:] - x0[:, :-1]
    sd = dx.std(dim=1)
    r = (x0.std(dim=1).mean() / sd.mean().clamp_min(1e-6)).detach()
    return size + F.mse_loss(r * dp.std(dim=1), r * sd)


def tsd_losses(out, x0: torch.Tensor, target_dev: torch.Tensor, f_p: torch.Tensor, style_model: StyleModel,
               layout: FeatureLayout, mean: torch.Tensor, std: torch.Tensor, parts_matrix: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The three losses of paper Eq. 8-10 for one batch.

    Args:
        out: ``TSDOutput`` of the model on the noised batch.
        x0: (B, T, D) clean normalised character features.
        target_dev: (B, T, 5, 6) body-part rotation deviations of the prompt motions,
            already interpolated to T frames (Eq. 9's ``group(interp(x^p))``).
        f_p: (B, C) the prompts' style features.
        mean, std: the character's feature normalisation; parts_matrix: (5, N).

    Returns (L_con, L_eng, L_sty)."""
    l_con = F.mse_loss(out.x0_content, x0)                                           # Eq. 8
    styled = out.x0_styled * std + mean
    r6 = styled[..., layout.rot].unflatten(-1, (layout.num_joints, 6))
    l_eng = F.mse_loss(part_deviation(r6, parts_matrix), target_dev)                 # Eq. 9
    f_p2 = style_model.encoder(style_model.decoder.head(out.f_omega_styled))[0]
    l_sty = F.mse_loss(f_p2, f_p)                                                    # Eq. 10
    return l_con, l_eng, l_sty


def canonical_axes(skeleton: Skeleton) -> np.ndarray:
    """(3, 3) taking the character's root-space vectors (FK without ``base``) to canonical
    axes (left +X, up +Y, forward +Z): the limb facing of the rest pose times ``base``'s
    rotation. Identity for the canonical skeleton, or (with a warning) when no joint map
    can be built."""
    from motions_runtime.retarget import limb_facing

    if tuple(skeleton.names) == tuple(canonical_skeleton().names):
        return np.eye(3)
    try:
        facing = limb_facing(skeleton)
    except MotionsError as e:
        log.warning("L_tr: no facing for this skeleton (%s); body-part offsets are compared in root space", e)
        return np.eye(3)
    base = np.eye(4) if skeleton.base is None else np.asarray(skeleton.base, np.float64)
    u, _, vt = np.linalg.svd(base[:3, :3])
    return facing @ (u @ vt)


class TransferLoss(torch.nn.Module):
    """L_tr (ours, not in the paper): the stylised branch must shift the character's body
    parts the way the prompt's style shifts a human body.

    With P_g the time-mean root-relative position of body part g's joints (FK, in
    character lengths, canonical axes via :func:`canonical_axes`):

        Δ_char = P_g(x̂0ᵖ) − sg(P_g(x̂0))            (stylised − content branch)
        Δ_k    = P̄_g(style k windows) − P̄_g(neutral windows)   (the prompt bank, canonical)
        L_tr   = ‖m_g (Δ_char − Δ_k)‖²

    for the prompt's style k; m_g masks the parts the character lacks (a chicken has no
    arms). Eq. 9 (L_eng) compares motion *energy* (deviations from the temporal mean), so
    posture styles (old: hunched; zombie: arms forward) were never asked of the character:
    α = 1 and α = 0 samples differed by only 0.01-0.02 in 6-D rotation units
    (docs/evaluation.md)."""

    def __init__(self, skeleton: Skeleton, length_unit: float):
        super().__init__()
        from motions_training.torch_fk import SkeletonFK

        self.fk = SkeletonFK(skeleton, length_unit)
        self.layout = FeatureLayout(skeleton.num_joints)
        f32 = lambda a: torch.tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        self.register_buffer("axes", f32(canonical_axes(skeleton)), persistent=False)
        pm = body_parts(skeleton).matrix()
        self.register_buffer("pm", f32(pm), persistent=False)
        self.register_buffer("mask", f32((pm.sum(1) > 0).astype(np.float32))[:, None], persistent=False)

    def parts(self, feats: torch.Tensor) -> torch.Tensor:
        """(B, T, D) denormalised features → (B, 5, 3) time-mean part positions."""
        r6 = feats[..., self.layout.rot].unflatten(-1, (self.layout.num_joints, 6))
        pos = self.fk(r6, torch.zeros(r6.shape[:-2] + (3,), dtype=r6.dtype)) @ self.axes.T   # (B, T, J, 3)
        return torch.einsum("gj,btjd->bgd", self.pm, pos) / pos.shape[1]

    def forward(self, out, mean: torch.Tensor, std: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        styled = self.parts(out.x0_styled * std + mean)
        with torch.no_grad():
            content = self.parts(out.x0_content * std + mean)
        return F.mse_loss(self.mask * (styled - content), self.mask * delta)


def style_posture_deltas(prompts: PromptSet, style_stats: NormStats) -> np.ndarray:
    """Δ_k (S, 5, 3) of :class:`TransferLoss`: per style of the prompt bank, the mean
    body-part position (root-relative, canonical lengths) of its windows minus that of the
    neutral windows (zeros when the bank has no neutral style)."""
    from motions_runtime.features import features_to_motion
    from motions_runtime.kinematics import fk

    can = canonical_skeleton()
    feats = style_stats.denormalize(prompts.x)                                   # (P, T, 147)
    pm = body_parts(can).matrix()
    unit = character_length(can)
    pos = []
    for f in feats:
        m = features_to_motion(f, can, CANONICAL_FPS, 1.0)
        p, _ = fk(can, m.local_rot, np.zeros_like(m.root_pos))
        pos.append(np.einsum("gj,tjd->gd", pm, p) / p.shape[0] / unit)
    pos = np.stack(pos)                                                          # (P, 5, 3)
    mean = np.stack([pos[prompts.style == k].mean(0) for k in range(len(prompts.styles))])
    if "neutral" not in prompts.styles:
        return np.zeros_like(mean, dtype=np.float32)
    return (mean - mean[prompts.styles.index("neutral")]).astype(np.float32)


#: the checkpoint format this module writes (the header's ``format``); ``/1`` is read too
TSD_FORMAT = "motions-tsd/2"
_TSD_LEGACY_FORMAT = "motions-tsd/1"


@dataclass(frozen=True)
class CharacterCheckpoint:
    """What a character (TSD or SinMDM) checkpoint carries besides its weights: the
    :class:`~motions_runtime.spec.CharacterSpec`, the optimisation step, the training
    config (as saved), the style model and the source clip it was trained with."""

    spec: CharacterSpec
    step: int
    train: dict
    style_model: str | None
    source: dict

    def to_extra(self, **more) -> dict:
        """The checkpoint header's ``extra`` object."""
        return {"spec": self.spec.to_dict(), "step": self.step, "train": self.train,
                "style_model": self.style_model, "source": self.source, **more}

    @classmethod
    def from_header(cls, path: Path, fmt: str, extra: dict, legacy_fmt: str) -> "CharacterCheckpoint":
        """Parse ``extra`` of a checkpoint of format ``fmt`` (the current one, or
        ``legacy_fmt``: flat keys, ``spec.spec_from_legacy_extra``)."""
        try:
            spec = (spec_from_legacy_extra(extra, str(path)) if fmt == legacy_fmt
                    else CharacterSpec.from_dict(extra.get("spec"), f"{path}: spec"))
        except SpecError as e:
            raise CharacterTrainError(str(e)) from None
        return cls(spec, int(extra.get("step", 0)), dict(extra.get("train") or {}), extra.get("style_model"),
                   dict(extra.get("source") or {}))


def _tensors(model: torch.nn.Module, state: dict | None) -> dict[str, torch.Tensor]:
    """The weights to save: ``state`` (EMA) or the model's, without the frozen D."""
    return {k: v for k, v in (state or model.state_dict()).items() if not k.startswith("canonical.")}


def read_safetensors(path: Path, formats: tuple[str, ...]) -> tuple[str, dict, dict, dict]:
    """(format, config, extra, tensors) of a checkpoint whose header format is one of
    ``formats``; :class:`CharacterTrainError` naming the file otherwise."""
    from safetensors import safe_open

    path = Path(path)
    if not path.exists():
        raise CharacterTrainError(f"{path}: no such checkpoint")
    with safe_open(str(path), "pt") as f:
        meta = f.metadata() or {}
        if meta.get("format") not in formats:
            raise CharacterTrainError(f"{path}: format {meta.get('format')!r} is none of {list(formats)}")
        state = {k: f.get_tensor(k) for k in f.keys()}
    return meta["format"], json.loads(meta["config"]), json.loads(meta["extra"]), state


def load_character_model(path: Path, style_model: StyleModel) -> tuple[TSDModel, CharacterCheckpoint]:
    """A trained TSD model (weights without the frozen D, which comes from ``style_model``)
    and its :class:`CharacterCheckpoint`."""
    fmt, config, extra, state = read_safetensors(path, (TSD_FORMAT, _TSD_LEGACY_FORMAT))
    ck = CharacterCheckpoint.from_header(path, fmt, extra, _TSD_LEGACY_FORMAT)
    model = TSDModel(TSDConfig.from_dict(config), ck.spec.skeleton.adjacency(), style_model.decoder)
    missing, unexpected = model.load_state_dict(state, strict=False)
    missing = [k for k in missing if not k.startswith("canonical.")]
    if missing or unexpected:
        raise CharacterTrainError(f"{path}: checkpoint does not fit the model (missing {missing[:3]}, "
                                  f"unexpected {unexpected[:3]})")
    return model, ck


def snapshot_name(cpu_minutes: float) -> str:
    """The file of the EMA weights saved at ``cpu_minutes`` of training CPU time."""
    return f"snap-cpu{cpu_minutes:g}.safetensors"


# ----------------------------------------------------------------------------- warm start
#: The TSD model's per-skeleton tensors: names, or prefixes ending in "." (``TSDModel``): the
#: character's TET tokens and graph, the per-joint heads and detail head, the QnA encoder's
#: input projection and the root net's first and last layers (over ``char_dim``). Their
#: shapes follow the skeleton; a warm start (:func:`warm_start`) leaves them as initialised.
PER_SKELETON: tuple[str, ...] = ("decoder.tet.tokens", "decoder.tet.gcl.adjacency", "decoder.heads.", "detail.",
                                 "encoder.in_proj.", "root_net.convs.0.")


def is_per_skeleton(name: str, config: TSDConfig) -> bool:
    """Whether the tensor ``name`` of a TSD model of ``config`` belongs to its skeleton
    (:data:`PER_SKELETON`, plus the root net's last layer, ``root_net.convs.{L-1}``)."""
    names = PER_SKELETON + (f"root_net.convs.{config.root_conv_layers - 1}.",)
    return any(name == p or (p.endswith(".") and name.startswith(p)) for p in names)


def shared_tensor_names(model: TSDModel) -> list[str]:
    """The trained tensors every skeleton's model of one preset has alike (QnA blocks, time
    embeddings, decoder layers, GCL linear, style conditioning): the trainable parameters
    that are not :func:`is_per_skeleton`. The frozen D and the prompt bank's reference
    statistics (buffers) are not among them."""
    return [n for n, p in model.named_parameters() if p.requires_grad and not is_per_skeleton(n, model.config)]


def warm_start(model: TSDModel, sources: list[Path]) -> dict[str, list[str]]:
    """Copy into ``model`` the shared tensors (:func:`shared_tensor_names`) of the trained
    character checkpoints ``sources`` (``model.safetensors`` of other characters, format
    ``motions-tsd/2``): one source's values, or the element-wise mean over several. The
    per-skeleton tensors keep their fresh initialisation.

    Raises:
        CharacterTrainError: naming the file, for a checkpoint that is not a TSD model, or
            whose shared tensors do not match the model's names and shapes (another preset
            or ablation).

    Returns:
        ``{"copied": names, "fresh": the trainable names left as initialised}``.
    """
    if not sources:
        raise CharacterTrainError("warm start: no checkpoint given")
    names = shared_tensor_names(model)
    own = dict(model.named_parameters())
    total = {n: torch.zeros_like(own[n], dtype=torch.float64) for n in names}
    for path in sources:
        _, config, _, state = read_safetensors(Path(path), (TSD_FORMAT,))
        theirs = {n for n in state if not n.startswith("canonical.") and not is_per_skeleton(n, TSDConfig.from_dict(config))
                  and n not in ("style_mu_ref", "style_sigma_ref")}
        missing, extra = sorted(set(names) - theirs), sorted(theirs - set(names))
        bad = [n for n in names if n in state and tuple(state[n].shape) != tuple(own[n].shape)]
        if missing or extra or bad:
            what = (f"shape {tuple(state[bad[0]].shape)} of {bad[0]} where this run has {tuple(own[bad[0]].shape)}"
                    if bad else f"missing {missing[:2]}, unexpected {extra[:2]}")
            raise CharacterTrainError(f"{path}: not a model of this run's size (dim {model.config.dim}, "
                                      f"{model.config.qna.blocks} QnA blocks): {what}")
        for n in names:
            total[n] += state[n].to(torch.float64)
    with torch.no_grad():
        for n in names:
            own[n].copy_((total[n] / len(sources)).to(own[n].dtype))
    fresh = [n for n, p in model.named_parameters() if p.requires_grad and n not in set(names)]
    log.info("warm start from %s: %d shared tensors copied%s; %d per-skeleton tensors left fresh: %s",
             ", ".join(str(p) for p in sources), len(names), " (their mean)" if len(sources) > 1 else "", len(fresh),
             ", ".join(fresh))
    return {"copied": names, "fresh": fresh}


def _check_clip(frames: int, fps: float) -> None:
    if frames < MIN_FRAMES:
        raise CharacterTrainError(f"the clip has {frames} frames at {fps:g} fps; at least {MIN_FRAMES} are needed")


def _training_clips(motion: Motion, cfg: CharacterTrainConfig, styles: list[str] | None):
    """The normalised clips stage 2 learns: the source at the training rate
    (:func:`model_fps`) and, for ``styles`` (the body-part objective; None for the paper's),
    its restyled targets. Returns (fps, length unit, source frames, NormStats, source
    (F, D), {style: (F_s, D)}); the stats are fitted on all of them (the targets share the
    source's channels)."""
    fps = model_fps(motion, cfg.fps)
    if cfg.fps is None and fps != CANONICAL_FPS:
        log.info("training at %g fps: the clip's main cycle is outside %g-%g frames at %g fps (model_fps)", fps,
                 *CYCLE_FRAMES, CANONICAL_FPS)
    feats, unit = source_features(motion, fps)
    _check_clip(feats.shape[0], fps)
    styled_raw = styled_targets(motion, fps, unit, styles, cfg.style_set) if styles is not None else {}
    stats = NormStats.fit([feats, *styled_raw.values()])
    xn = stats.normalize(feats).astype(np.float32)
    styled = {k: stats.normalize(v).astype(np.float32) for k, v in styled_raw.items()}
    return fps, unit, int(feats.shape[0]), stats, xn, styled


class _PromptDraw:
    """The style prompts of one batch: a motion window of the prompt set per sample, or,
    with probability ``text_prompt_prob``, a training phrase turned into (f_p, μ, σ) by the
    bank (the window index then follows the phrase's style, so a body-part target exists).
    ``__call__(rng, b)`` → (window indices (b,), f_p, μ, σ (b, C) tensors); the random
    draws are made in a fixed order (the run is reproducible from its seed)."""

    def __init__(self, prompts: PromptSet, usable: np.ndarray, body: bool, styled: dict, style_model: StyleModel,
                 text_prompt_prob: float):
        self.prompts, self.usable, self.body, self.styled = prompts, usable, body, styled
        self.encoder, self.text_prompt_prob = style_model.encoder, text_prompt_prob
        self.px = torch.from_numpy(prompts.x)
        self.by_style = [np.flatnonzero(prompts.style == k) for k in range(len(prompts.styles))]

    def __call__(self, rng: np.random.Generator, b: int):
        ps = self.prompts
        pi = rng.choice(self.usable, size=b)
        with torch.no_grad():
            f_p, _, mu, sigma = self.encoder(self.px[pi])
        use_text = rng.random(b) < self.text_prompt_prob
        for i in np.flatnonzero(use_text):
            li = rng.integers(len(ps.texts))
            k = ps.text_style[li]
            if self.body and ps.styles[k] not in self.styled:
                continue
            pi[i] = rng.choice(self.by_style[k])
            fp_i, mu_i, sg_i = ps.bank.lookup(ps.text_emb[li])
            f_p[i], mu[i], sigma[i] = torch.from_numpy(fp_i), torch.from_numpy(mu_i), torch.from_numpy(sg_i)
        return pi, f_p, mu, sigma


def _paper_objective(cfg: CharacterTrainConfig, prompts: PromptSet, style_model: StyleModel, style_stats: NormStats,
                     layout: FeatureLayout, stats: NormStats, pm: torch.Tensor, sk: Skeleton, unit: float,
                     noiser: "L.Noiser"):
    """The paper's stage-2 objective (``style_target="paper"``): Eq. 11 (L_con + ν_eng L_eng
    + ν_sty L_sty against the prompt window) plus our L_tr. Returns
    ``loss(net, x0 (B, T, D) array, t, pi, f_p, μ, σ, sl) → (loss, terms)``."""
    transfer = TransferLoss(sk, unit) if cfg.nu_tr > 0 else None
    deltas = torch.from_numpy(style_posture_deltas(prompts, style_stats)) if transfer is not None else None
    pdev = torch.from_numpy(prompts.r6_dev)
    mean_t = torch.tensor(stats.mean, dtype=torch.float32)
    std_t = torch.tensor(stats.std, dtype=torch.float32)

    def loss(net, x0_np: np.ndarray, t, pi, f_p, mu, sigma, sl):
        x0 = torch.from_numpy(x0_np)                                                # (B, T, D)
        x_t = noiser(x0, t, torch.randn_like(x0))
        out = net("forward", x_t[sl], t[sl].float(), f_p[sl], mu[sl], sigma[sl])
        target = F.interpolate(pdev[pi].flatten(2).transpose(1, 2), size=x0.shape[1], mode="linear",
                               align_corners=True).transpose(1, 2).unflatten(2, (5, 6))
        l_con, l_eng, l_sty = tsd_losses(out, x0[sl], target[sl], f_p[sl], style_model, layout, mean_t, std_t, pm)
        total = l_con + cfg.nu_eng * l_eng + cfg.nu_sty * l_sty                       # Eq. 11
        l_tr = (transfer(out, mean_t, std_t, deltas[torch.from_numpy(prompts.style[pi])][sl])
                if transfer is not None else torch.zeros(()))
        total = total + cfg.nu_tr * l_tr                                              # ours (TransferLoss)
        return total, {"con": l_con, "eng": l_eng, "sty": l_sty, "tr": l_tr}

    return loss


def train_character(run: Path, motion: Motion, style_model_path: Path, cfg: CharacterTrainConfig, *,
                    prompts: PromptSet | None = None, source: dict | None = None, resume: bool = False,
                    init_from: Path | str | list[Path | str] | tuple = (),
                    progress: Callable[[int, int, dict], None] | None = None) -> Path:
    """Train (or resume) a character's TSD model in ``run``; returns ``model.safetensors``.

    ``init_from``: trained models of other characters (``model.safetensors``) to warm-start
    from (:func:`warm_start`: their shared tensors, the mean of several; the per-skeleton
    ones fresh); recorded in the checkpoints' header (``init_from``). A resumed run
    continues from its checkpoint and ignores it.

    ``cfg.max_cpu_minutes`` stops the loop when its process CPU time is spent, and
    ``cfg.snapshot_cpu_minutes`` saves the EMA weights as ``snap-cpu{M:g}.safetensors``
    when it passes each M (the clock of ``log.jsonl``'s ``cpu``: the run writer's, made
    just before the loop; a resumed run's clock starts again at 0).

    Under ``torchrun`` every process trains on its share of the global batch
    ``cfg.batch`` (:class:`motions_training.loop.Dist`) and rank 0 writes the run.

    The clips (:func:`_training_clips`), the prompt draw (:class:`_PromptDraw`) and the
    paper's objective (:func:`_paper_objective`) are steps of their own; what stays here
    (about 95 lines) is the model set-up, the step and the checkpoint closure that shares
    its state, kept together so one reads what a step does in one place."""
    dist = L.Dist.from_env()
    run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    style_model, sextra = load_checkpoint(style_model_path)
    style_model.eval()
    for p in style_model.parameters():
        p.requires_grad_(False)
    style_stats = style_norm(sextra, style_model_path)
    body = cfg.style_target == "body_parts"
    if prompts is None:
        prompts = PromptSet.load(run / "prompts.npz")
    fps, unit, n_frames, stats, xn, styled = _training_clips(motion, cfg, prompts.styles if body else None)
    sk = motion.skeleton
    layout = FeatureLayout.for_motion(motion)
    parts = body_parts(sk)
    pm = torch.tensor(parts.matrix(), dtype=torch.float32)
    ckpt = run / "checkpoint.safetensors"
    step = 0
    rng = np.random.default_rng(cfg.seed)
    init_from = [Path(p) for p in ([init_from] if isinstance(init_from, (str, Path)) else init_from)]
    if resume and ckpt.exists():
        model, prev = load_character_model(ckpt, style_model)
        step = prev.step
        rng = np.random.default_rng([cfg.seed, step])
        if init_from:
            log.info("resuming from %s: the warm start (init_from) was applied when the run began", ckpt)
    else:
        tsd = tsd_config(cfg.model, sk.num_joints, canonical_dim=style_model.decoder.config.dim,
                         **cfg.tsd_overrides(layout))
        model = TSDModel(tsd, sk.adjacency(), style_model.decoder)
        model.set_style_reference(prompts.bank.mu.mean(0), prompts.bank.sigma.mean(0))
        if init_from:
            warm_start(model, init_from)
    stepper = L.Stepper(model, model.trainable_parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay,
                        warmup=cfg.warmup, steps=cfg.steps, ema=cfg.ema)
    if resume:
        stepper.load(run / "optimizer.pt", run / "model.safetensors")
    net = dist.wrap(L.Method(model))
    sched = dif.cosine_schedule(1000)
    noiser = L.Noiser(sched)
    cyclic = clip_loops(motion.resample(fps)) if cfg.cyclic is None else cfg.cyclic
    log.info("training crops %s the clip's seam", "wrap across" if cyclic else "stay inside")
    sampler = ClipSampler(xn, cfg, rng, cyclic)
    crop_t = sampler.crop_length()
    if not cyclic:
        crop_t = min([crop_t] + [int(v.shape[0] * cfg.resize_min) for v in styled.values()])
    usable = (np.flatnonzero(np.isin(prompts.style, [prompts.styles.index(k) for k in styled])) if body
              else np.arange(len(prompts.x)))
    if body and usable.size == 0:
        raise CharacterTrainError("no prompt of the bank has a character style profile (char_styles.PROFILES)")
    paper_loss = None if body else _paper_objective(cfg, prompts, style_model, style_stats, layout, stats, pm, sk,
                                                    unit, noiser)
    spec = CharacterSpec(sk, layout, stats, sched, fps, unit, dif.Prediction.X0, n_frames, parts.named(sk))
    header = CharacterCheckpoint(spec, step, cfg.to_dict(), str(style_model_path), source or {})
    writer = L.RunWriter(run, dist)
    budget = L.TimeBudget(cfg.max_minutes, dist)
    sl = dist.share(cfg.batch)
    provenance = {"init_from": [str(p) for p in init_from]} if init_from else {}
    # CPU minutes since the writer was made (log.jsonl's clock) → the snapshots still to save
    snaps = sorted(m for m in cfg.snapshot_cpu_minutes if not (run / snapshot_name(m)).exists())
    model.train()

    def _checkpoint(step: int) -> bool:
        """Save when due; True when the wall-clock or CPU budget is spent (the loop stops)."""
        cpu_min = (time.process_time() - writer.cpu0) / 60            # rank 0's decides (Dist.agree)
        out_of_cpu = dist.agree(cfg.max_cpu_minutes is not None and cpu_min >= cfg.max_cpu_minutes)
        out_of_time = budget.spent() or out_of_cpu
        ck = dataclasses.replace(header, step=step)
        while snaps and dist.agree(cpu_min >= snaps[0]):
            writer.save_tensors(snapshot_name(snaps[0]), _tensors(model, stepper.ema),
                                L.checkpoint_meta(TSD_FORMAT, model.config.to_dict(),
                                                  ck.to_extra(ema=cfg.ema, cpu_minutes=round(cpu_min, 3), **provenance)))
            log.info("step %d: %.2f CPU minutes, saved %s", step, cpu_min, snapshot_name(snaps.pop(0)))
        if step % cfg.checkpoint_every == 0 or step == cfg.steps or out_of_time:
            writer.save_tensors(ckpt.name, _tensors(model, None),
                                L.checkpoint_meta(TSD_FORMAT, model.config.to_dict(), ck.to_extra(**provenance)))
            writer.save_tensors("model.safetensors", _tensors(model, stepper.ema),
                                L.checkpoint_meta(TSD_FORMAT, model.config.to_dict(),
                                                  ck.to_extra(ema=cfg.ema, **provenance)))
            writer.save_optimizer(stepper.opt)
        if out_of_cpu:
            log.warning("stopping at step %d of %d: the %.1f-CPU-minute budget is spent", step, cfg.steps,
                        cfg.max_cpu_minutes)
        elif out_of_time:
            log.warning("stopping at step %d of %d: the %.1f-minute budget is spent", step, cfg.steps,
                        cfg.max_minutes)
        return out_of_time
    draw = _PromptDraw(prompts, usable, body, styled, style_model, cfg.text_prompt_prob)
    # the crops' source: each clip with its foot contacts as extra columns (FootLoss), so one
    # crop cuts both alike; without the term, the clips themselves (the same random draws)
    feet = ground_joints(sk) if body and cfg.nu_foot else ()           # a quadruped's forefeet too
    if body and cfg.nu_foot and not feet:
        log.warning("nu_foot %g: the skeleton has no feet (body_parts), so the foot term is off", cfg.nu_foot)
    d_feat = layout.dim
    chan_w = torch.ones(d_feat)                                         # the x0-MSE's channel weights
    chan_w[layout.root] = cfg.root_weight
    if feet:
        foot_loss = FootLoss(sk, unit, layout, feet, fps)
        mean_t = torch.tensor(stats.mean, dtype=torch.float32)
        std_t = torch.tensor(stats.std, dtype=torch.float32)
        with_contacts = lambda x: np.concatenate(                                     # noqa: E731
            [x, clip_contacts(x, stats, sk, fps, unit, layout, feet)], axis=1)
        crop_src, crop_styled = with_contacts(xn), {k: with_contacts(v) for k, v in styled.items()}
    else:
        crop_src, crop_styled = xn, styled
    try:
        while step < cfg.steps:
            b = cfg.batch                                                            # the global batch
            pi, f_p, mu, sigma = draw(rng, b)
            t = noiser.timesteps(rng, b)
            if body:
                # the prompt's style target (or, for style dropout, the source on the content branch)
                uncond = rng.random(b) < cfg.p_uncond
                crops = torch.from_numpy(np.stack([
                    sampler.crop(crop_src if u else crop_styled[prompts.styles[prompts.style[k]]], crop_t)
                    for u, k in zip(uncond, pi)]))                                   # (B, T, D [+ K])
                x0, contact = crops[..., :d_feat].contiguous(), crops[..., d_feat:]  # (B, T, D), (B, T, K)
                x_t = torch.from_numpy(dif.q_sample(sched, x0.numpy(), t.numpy(), rng.standard_normal(x0.shape)
                                                    .astype(np.float32)))
                alpha = torch.from_numpy((~uncond).astype(np.float32))
                pred = net("denoise", x_t[sl], t[sl].float(), f_p[sl], mu[sl], sigma[sl], alpha[sl])
                con = channel_mse(pred, x0[sl], chan_w)                              # Eq. 8 on both branches
                terms = {"con": con}
                loss = con
                if cfg.nu_amp:
                    terms["amp"] = amplitude_loss(pred, x0[sl])
                    loss = loss + cfg.nu_amp * terms["amp"]
                if cfg.nu_vel:
                    terms["vel"] = F.mse_loss(pred[:, 1:] - pred[:, :-1], x0[sl][:, 1:] - x0[sl][:, :-1])
                    loss = loss + cfg.nu_vel * terms["vel"]
                if feet:
                    # "signal": × ᾱ_t, the x0-prediction's share of signal; "joints": the root's
                    # travel is left to the x0-MSE (docs/training.md, "Feet that stay planted,
                    # without holding the root back")
                    fw = noiser.sqrt_ab[t[sl]] ** 2 if cfg.foot_weighting == "signal" else None
                    terms["foot"] = foot_loss(pred, x0[sl], mean_t, std_t, contact[sl], fw,
                                              root_detached=cfg.foot_grad == "joints")
                    loss = loss + cfg.nu_foot * terms["foot"]
            else:
                loss, terms = paper_loss(net, sampler.batch(b), t, pi, f_p, mu, sigma, sl)
            stepper.update(loss, step)
            step += 1
            vals = dist.mean({"loss": loss.item(), "con": 0.0, "eng": 0.0, "sty": 0.0, "tr": 0.0} | {
                k: v.item() for k, v in terms.items()})
            if step % cfg.log_every == 0 or step == cfg.steps:
                writer.log(step, vals)
            if progress:
                progress(step, cfg.steps, vals)
            if _checkpoint(step):
                break
    finally:
        writer.close()
    return run / "model.safetensors"


# ----------------------------------------------------------------------------- sampling
def sample_character(model: TSDModel, ck: CharacterCheckpoint, f_p: np.ndarray, mu: np.ndarray, sigma: np.ndarray,
                     *, frames: int, variations: int = 1, seed: int = 0, alpha: float = 1.0,
                     steps: int = dif.DEFAULT_DDIM_STEPS, sampler: dif.Sampler = dif.Sampler.DDIM,
                     guidance: float = 1.0, progress=None) -> list[Motion]:
    """Generate ``variations`` clips of ``frames`` frames (torch eager denoiser, the
    runtime's numpy sampler) with the model of checkpoint ``ck``
    (:func:`load_character_model`). Returns Motions on the character's skeleton."""
    from motions_runtime.features import features_to_motion

    if frames < MIN_FRAMES:
        raise CharacterTrainError(f"frames must be >= {MIN_FRAMES}, got {frames}")
    if not 0.0 <= alpha <= 1.0:
        raise CharacterTrainError(f"alpha must be in [0, 1], got {alpha}")
    model.eval()
    spec = ck.spec
    sched, sk, stats, layout = spec.schedule, spec.skeleton, spec.norm, spec.layout
    d = layout.dim
    b = variations
    fp = torch.from_numpy(np.repeat(np.asarray(f_p, np.float32)[None], b, 0))
    mu_t = torch.from_numpy(np.repeat(np.asarray(mu, np.float32)[None], b, 0))
    sg = torch.from_numpy(np.repeat(np.asarray(sigma, np.float32)[None], b, 0))

    @torch.no_grad()
    def denoise_at(x_t: np.ndarray, t: int, al: np.ndarray) -> np.ndarray:
        n = x_t.shape[0] // b                       # 1, or 2 with guidance (rows repeat the code)
        s = torch.full((x_t.shape[0],), float(t))
        return model.denoise(torch.from_numpy(x_t), s, fp.repeat(n, 1), mu_t.repeat(n, 1), sg.repeat(n, 1),
                             torch.from_numpy(al)).numpy()

    denoise = dif.guided_denoiser(denoise_at, float(alpha), float(guidance))
    x = dif.sample(denoise, sched, (b, frames, d), sampler=sampler, steps=steps, rng=np.random.default_rng(seed),
                   progress=progress)
    feats = stats.denormalize(x)
    return [features_to_motion(feats[i], sk, spec.fps, spec.length_unit, layout=layout) for i in range(b)]
