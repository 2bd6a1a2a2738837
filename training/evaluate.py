"""The evaluation protocol of paper §4.2 / Table 1 on our data (DESIGN §10): our TSD model
against SinMDM, SinMDM* and the ablations, on human (canonical) and non-human sources,
with motion and text style prompts.

Protocol (``EvalConfig``; ``motions-eval`` runs it):

1. **Sources**: canonical-skeleton walk, run, jump and idle clips (DeepMimic walk / run /
   jump and the 0 A.D. spearman's idle, retargeted) and non-human characters (Wuson, the
   0 A.D. horse, chicken and deer walks).
2. **Prompts**: per style, a *motion* prompt (the style operator applied to the DeepMimic
   walker's forward walk, 60 frames), a *text* prompt (a training phrase of the style) and
   an *unseen text* prompt (a held-out paraphrase, never used in stage 1 or 2).
3. **Methods** (same budget: steps, batch, crop, learning-rate schedule, seed):
   ``motions`` (TSD), ``sinmdm`` (QnA diffusion trained on the style motion retargeted to
   the character, stylised by ILVR harmonisation with the source; text prompts retrieve
   their style motion from the prompt bank, our substitute for the paper's MDM step),
   ``sinmdm_star`` (trained on the source only, prompt ignored), and the ablations
   ``motions_clip`` (MotionCLIP-style: no f_p key), ``motions_no_tet``, ``motions_no_gcl``.
4. **Samples**: N per (source, prompt) of twice the source's length, seeds 0..N-1 (one
   batch, ``seed`` fixed), DDIM.
5. **Metrics** (``motions_training.metrics``), generated motion taken into the canonical
   space the same way for every method (``retarget_to_canonical``; human sources already
   are canonical):
   content FMD (E's content features, mean-pooled f_m per window, vs the source's),
   style FMD (E's f_p vs the style operator applied to the canonical source), Glo-D / Loc-D /
   coverage (GANimator, on the character's own per-frame features vs the source), style
   accuracy (a classifier on the style library's labels), content accuracy (an action
   classifier), foot skating and jitter on the character's own skeleton.

Ranking (``mean_rank``): per (source, prompt) group and metric, methods are ranked (1 =
best; ties share the mean rank) and ranks are averaged over groups and metrics. Ranked
metrics and directions: :data:`RANKED`. ``mean_rank`` ranks all methods together;
``mean_rank_vs_baselines`` ranks ours against SinMDM and SinMDM* only (:data:`BASELINE_SET`,
the comparison of the paper's Table 1, where the ablations are a separate study).
"""

from __future__ import annotations

import json
import logging
import os
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from motions_runtime import paths
from motions_runtime.canonical import canonical_skeleton
from motions_runtime.errors import MotionsError
from motions_runtime.features import FeatureLayout, NormStats, character_length, features_to_motion, motion_to_features
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

REPO = paths.project_root()

#: method name → (kind, TSD ablation switches)
METHODS: dict[str, dict] = {
    "motions": {"kind": "tsd"},
    "sinmdm": {"kind": "sinmdm"},
    "sinmdm_star": {"kind": "sinmdm_star"},
    "motions_clip": {"kind": "tsd", "clip_style": True},
    "motions_no_tet": {"kind": "tsd", "use_tet": False},
    "motions_no_gcl": {"kind": "tsd", "use_gcl": False},
}

#: ours and the two baselines: the set ranked in ``mean_rank_vs_baselines``
BASELINE_SET: tuple[str, ...] = ("motions", "sinmdm", "sinmdm_star")

#: metric → +1 (higher is better) or −1 (lower is better), the metrics of ``mean_rank``
RANKED: dict[str, int] = {"content_fmd": -1, "style_fmd": -1, "glo_d": +1, "loc_d": +1, "style_acc": +1,
                          "content_acc": +1, "foot_skating": -1}
#: every metric written per row (the ranked ones, then the rest)
METRICS = tuple(RANKED) + ("coverage", "jitter")


class EvalError(MotionsError):
    """The evaluation protocol cannot run."""


@dataclass(frozen=True)
class Source:
    """One source clip: ``human`` sources are retargeted to the canonical skeleton."""

    key: str
    file: str                  # relative to the repository
    animation: str | None
    human: bool
    action: str


FULL_SOURCES = (
    Source("human_walk", "data/human/deepmimic/humanoid3d_walk.txt", None, True, "walk"),
    Source("human_run", "data/human/deepmimic/humanoid3d_run.txt", None, True, "run"),
    Source("human_jump", "data/human/deepmimic/humanoid3d_jump.txt", None, True, "jump"),
    Source("human_idle", "data/characters/zeroad/human_male_spearman.glb", "idle", True, "idle"),
    Source("wuson_walk", "data/characters/wuson/Testwuson.glb", "Wuson_Walk", False, "walk"),
    Source("horse_walk", "data/characters/zeroad/horse.glb", "walk", False, "walk"),
    Source("chicken_walk", "data/characters/zeroad/chicken.glb", "walk", False, "walk"),
    Source("deer_walk", "data/characters/zeroad/deer.glb", "walk", False, "walk"),
)
SOURCES = {s.key: s for s in FULL_SOURCES}


@dataclass(frozen=True)
class EvalConfig:
    """What ``motions-eval`` runs (defaults = the full protocol)."""

    sources: tuple[str, ...] = tuple(SOURCES)
    methods: tuple[str, ...] = tuple(METHODS)
    styles: tuple[str, ...] = ("old", "zombie")
    prompt_kinds: tuple[str, ...] = ("motion", "text", "text_unseen")
    model: str = "cpu"                     # TSD preset (and SinMDM's QnA sizes)
    steps: int = 300                       # training budget per model (all methods)
    batch: int = 8
    max_minutes: float | None = 3.0        # per model
    samples: int = 10                      # N per (source, prompt)
    sample_steps: int = 50                 # DDIM steps
    length_factor: float = 2.0             # samples are this × the source length
    ilvr_factor: int = 8                   # SinMDM harmonisation low-pass (frames)
    seed: int = 0
    workers: int = 2
    threads: int = 1
    classifier_cap: int = 6                # 0 A.D. clips per action in the classifiers' library
    classifier_styles: tuple[str, ...] | None = None   # None = every operator
    include_zeroad: bool = True            # 0 A.D. bipeds (shared data) in the classifiers' library

    def to_dict(self) -> dict:
        return asdict(self)


QUICK = EvalConfig(sources=("human_walk", "chicken_walk"), styles=("old",), prompt_kinds=("motion", "text_unseen"),
                   model="cpu", steps=20, batch=2, max_minutes=1.0, samples=2, sample_steps=4, workers=1,
                   classifier_cap=1, classifier_styles=("neutral", "old", "zombie", "proud"), include_zeroad=False)


@dataclass(frozen=True)
class Prompt:
    key: str                   # e.g. "old/motion"
    style: str
    kind: str                  # "motion" | "text" | "text_unseen"
    text: str | None


# ============================================================================ data


def _resolve(p: str | Path) -> Path:
    q = Path(p)
    return q if q.is_absolute() else REPO / q


def load_source(src: Source) -> Motion:
    """The source clip at 30 fps: canonical for human sources, the character's own
    skeleton otherwise."""
    from motions_runtime.formats import load_motion
    from motions_runtime.retarget import retarget_to_canonical

    m = load_motion(_resolve(src.file), src.animation)
    if src.human:
        m = retarget_to_canonical(m)
    return m.resample(30.0).replace(name=src.key)


def to_canonical(motion: Motion) -> Motion:
    """Generated or source motion in the canonical space, the same way for every method."""
    from motions_runtime.retarget import retarget_to_canonical

    if motion.skeleton.names == canonical_skeleton().names:
        return motion
    return retarget_to_canonical(motion)


def motion_prompt(style: str, seed: int = 0) -> Motion:
    """The motion prompt of ``style``: the operator applied to the DeepMimic walker's
    forward walk, its first 60-frame window."""
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.retarget import retarget_to_canonical
    from motions_training.style_library import build_style_library

    walker = retarget_to_canonical(read_deepmimic(paths.data_dir() / "human/deepmimic/walker/0walk_forward.txt"))
    lib = build_style_library([walker.resample(30.0)], window=60, stride=60, styles=[style], intensities=(1.0,),
                              seed=seed)
    if not lib:
        raise EvalError(f"no {style} prompt window could be built")
    return lib[0].motion.replace(name=f"{style}-prompt")


def build_prompts(cfg: EvalConfig) -> list[Prompt]:
    from motions_training.style_ops import STYLES

    out = []
    for s in cfg.styles:
        if s not in STYLES:
            raise EvalError(f"unknown style {s!r}; known: {sorted(STYLES)}")
        for kind in cfg.prompt_kinds:
            text = None if kind == "motion" else (STYLES[s].labels[0] if kind == "text" else STYLES[s].held_out_labels[0])
            out.append(Prompt(f"{s}/{kind}", s, kind, text))
    return out


def _motion_arrays(ms: list[Motion]) -> dict:
    return {"local_rot": np.stack([m.local_rot for m in ms]).astype(np.float32),
            "root_pos": np.stack([m.root_pos for m in ms]).astype(np.float32)}


def _motions_from(arrays, skeleton: Skeleton, fps: float) -> list[Motion]:
    return [Motion(skeleton, arrays["local_rot"][i], arrays["root_pos"][i], fps)
            for i in range(arrays["local_rot"].shape[0])]


# ============================================================================ setup


def prepare(cfg: EvalConfig, out: Path, style_model: Path) -> dict:
    """Prompt bank, prompt conditioning (f_p, μ, σ) and SinMDM style motions, once, in
    ``out/protocol.npz`` + ``out/prompts.npz``."""
    import torch

    from motions_training.encoders import MiniLMEfficientNetEncoder
    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import PromptSet, build_prompt_set, default_prompt_sources

    out.mkdir(parents=True, exist_ok=True)
    sm, sextra = load_checkpoint(style_model)
    sm.eval()
    stats = NormStats(np.asarray(sextra["norm_mean"]), np.asarray(sextra["norm_std"]))
    enc = MiniLMEfficientNetEncoder()
    if not (out / "prompts.npz").exists():
        build_prompt_set(sm, stats, default_prompt_sources(paths.data_dir()), enc, seed=cfg.seed).save(out / "prompts.npz")
    ps = PromptSet.load(out / "prompts.npz")
    canon = canonical_skeleton()
    cond, style_motions, info = {}, {}, {}
    for p in build_prompts(cfg):
        if p.kind == "motion":
            m = motion_prompt(p.style, cfg.seed)
            x = stats.normalize(motion_to_features(m, 1.0)).astype(np.float32)
            with torch.no_grad():
                f_p, _, mu, sigma = sm.encoder(torch.from_numpy(x)[None])
            cond[p.key] = (f_p[0].numpy(), mu[0].numpy(), sigma[0].numpy())
            style_motions[p.key] = m
            info[p.key] = {"style_motion": "prompt"}
        else:
            z = np.asarray(enc.encode_text([p.text]), np.float32)[0]
            cond[p.key] = ps.bank.lookup(z)
            top = int(np.argmax(ps.bank.scores(z)))           # SinMDM: the retrieved style motion
            feats = stats.denormalize(ps.x[top])
            style_motions[p.key] = features_to_motion(feats, canon, 30.0, 1.0).replace(name=f"bank-{top}")
            info[p.key] = {"style_motion": f"bank window {top} ({ps.bank.styles[top]})",
                           "retrieved_style": ps.bank.styles[top]}
    arrays = {}
    for k, (f_p, mu, sigma) in cond.items():
        arrays[f"{k}|f_p"], arrays[f"{k}|mu"], arrays[f"{k}|sigma"] = f_p, mu, sigma
        arrays[f"{k}|local_rot"] = style_motions[k].local_rot
        arrays[f"{k}|root_pos"] = style_motions[k].root_pos
    tmp = out / "protocol.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, out / "protocol.npz")
    return info


def _load_protocol(out: Path):
    z = np.load(out / "protocol.npz")
    keys = sorted({k.split("|")[0] for k in z.files})
    canon = canonical_skeleton()
    cond = {k: (z[f"{k}|f_p"], z[f"{k}|mu"], z[f"{k}|sigma"]) for k in keys}
    style_motions = {k: Motion(canon, z[f"{k}|local_rot"], z[f"{k}|root_pos"], 30.0, k) for k in keys}
    return cond, style_motions


# ============================================================================ jobs


@dataclass(frozen=True)
class Job:
    source: str
    method: str
    prompts: tuple[str, ...]     # prompt keys this job samples
    model_key: str               # sub-folder of the trained model


def plan_jobs(cfg: EvalConfig, prompts: list[Prompt], info: dict | None = None) -> list[Job]:
    """One job per trained model. SinMDM trains one model per *style motion*: prompts
    whose style motion is the same (two texts retrieving one bank window) share it."""
    info = info or {}
    by_motion: dict[str, list[str]] = {}
    for p in prompts:
        ident = p.key if info.get(p.key, {}).get("style_motion", "prompt") == "prompt" else info[p.key]["style_motion"]
        by_motion.setdefault(ident, []).append(p.key)
    jobs = []
    for s in cfg.sources:
        for meth in cfg.methods:
            kind = METHODS[meth]["kind"]
            if kind == "sinmdm":
                for keys in by_motion.values():
                    jobs.append(Job(s, meth, tuple(keys), keys[0].replace("/", "-")))
            else:
                jobs.append(Job(s, meth, tuple(p.key for p in prompts), "model"))
    # the expensive TSD trainings first, so the two workers finish together
    return sorted(jobs, key=lambda j: METHODS[j.method]["kind"] != "tsd")


def _train_cfg(cfg: EvalConfig, **kw):
    from motions_training.train_character import CharacterTrainConfig

    return CharacterTrainConfig(model=cfg.model, steps=cfg.steps, batch=cfg.batch, max_minutes=cfg.max_minutes,
                                seed=cfg.seed, checkpoint_every=10 ** 9, log_every=25, **kw)


def run_job(job: Job, cfg: EvalConfig, out: Path, style_model: Path) -> dict:
    """Train one model (unless already trained) and write its samples
    ``out/samples/<source>/<method>/<prompt>.npz``. Runs in a worker process."""
    import torch

    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    src = SOURCES[job.source]
    motion = load_source(src)
    frames = int(round(cfg.length_factor * motion.num_frames))
    cond, style_motions = _load_protocol(out)
    run = out / "models" / job.source / job.method / job.model_key
    sdir = out / "samples" / job.source / job.method
    sdir.mkdir(parents=True, exist_ok=True)
    kind = METHODS[job.method]["kind"]
    trained = (run / "model.safetensors").exists()
    if kind == "tsd":
        from motions_training.style_model import load_checkpoint
        from motions_training.train_character import (PromptSet, load_character_model, sample_character,
                                                      train_character)

        flags = {k: v for k, v in METHODS[job.method].items() if k != "kind"}
        if not trained:
            train_character(run, motion, style_model, _train_cfg(cfg, **flags), prompts=PromptSet.load(out / "prompts.npz"),
                            source={"file": src.file, "animation": src.animation})
        sm, _ = load_checkpoint(style_model)
        model, extra = load_character_model(run / "model.safetensors", sm)
        t1 = time.perf_counter()
        for pk in job.prompts:
            f_p, mu, sigma = cond[pk]
            ms = sample_character(model, extra, f_p, mu, sigma, frames=frames, variations=cfg.samples, seed=cfg.seed,
                                  alpha=1.0, steps=cfg.sample_steps)
            _save_samples(sdir / f"{pk.replace('/', '-')}.npz", ms)
    else:
        from motions_training.sinmdm import load_sinmdm, sample_sinmdm, train_sinmdm

        reference = None
        if kind == "sinmdm":
            style = style_motions[job.prompts[0]]          # the job's prompts share it
            if not src.human:
                from motions_runtime.retarget import retarget_from_canonical

                style = retarget_from_canonical(style, motion.skeleton)
            train_on = style
            reference = motion
        else:
            train_on = motion
        if not trained:
            train_sinmdm(run, train_on, _train_cfg(cfg), source={"file": src.file, "animation": src.animation})
        model, extra = load_sinmdm(run / "model.safetensors")
        t1 = time.perf_counter()
        ms = sample_sinmdm(model, extra, frames=frames, variations=cfg.samples, seed=cfg.seed, steps=cfg.sample_steps,
                           reference=reference, ilvr_factor=cfg.ilvr_factor)
        for pk in job.prompts:                       # SinMDM*: the same samples for every prompt
            _save_samples(sdir / f"{pk.replace('/', '-')}.npz", ms)
    steps_done = _steps_done(run)
    return {"source": job.source, "method": job.method, "model": job.model_key, "train_seconds": round(t1 - t0, 1),
            "sample_seconds": round(time.perf_counter() - t1, 1), "steps": steps_done, "trained_now": not trained}


def _steps_done(run: Path) -> int:
    try:
        lines = (run / "log.jsonl").read_text().strip().splitlines()
        return int(json.loads(lines[-1])["step"]) if lines else 0
    except (OSError, ValueError, KeyError):
        return 0


def _save_samples(path: Path, ms: list[Motion]) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **_motion_arrays(ms))
    os.replace(tmp, path)


def _worker_init(threads: int) -> None:
    os.environ["OMP_NUM_THREADS"] = str(threads)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def run_jobs(jobs: list[Job], cfg: EvalConfig, out: Path, style_model: Path, progress=None) -> list[dict]:
    """Every job, ``cfg.workers`` at a time (spawned processes, ``cfg.threads`` torch
    threads each). Jobs whose samples exist are skipped (the run resumes)."""
    todo = [j for j in jobs if not all((out / "samples" / j.source / j.method / f"{p.replace('/', '-')}.npz").exists()
                                       for p in j.prompts)]
    done: list[dict] = []
    if not todo:
        return done
    if cfg.workers <= 1:
        for j in todo:
            done.append(run_job(j, cfg, out, style_model))
            if progress:
                progress(len(done), len(todo), done[-1])
        return done
    import multiprocessing as mp

    with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                             initargs=(cfg.threads,)) as ex:
        futs = [ex.submit(run_job, j, cfg, out, style_model) for j in todo]
        for f in as_completed(futs):
            done.append(f.result())
            if progress:
                progress(len(done), len(todo), done[-1])
    return done


# ============================================================================ metrics


class StyleFeatures:
    """The frozen style encoder E as the metric's feature extractor: per window of a
    canonical motion, the content feature (time mean of f_m) and the style feature f_p."""

    def __init__(self, style_model: Path, window: int = 60):
        from motions_training.style_model import load_checkpoint

        self.model, extra = load_checkpoint(style_model)
        self.model.eval()
        self.stats = NormStats(np.asarray(extra["norm_mean"]), np.asarray(extra["norm_std"]))
        self.window = window

    def windows(self, canon: Motion, stride: int) -> np.ndarray:
        x = self.stats.normalize(motion_to_features(canon, 1.0)).astype(np.float32)
        w = min(self.window, x.shape[0])
        starts = range(0, x.shape[0] - w + 1, max(1, stride))
        return np.stack([x[s:s + w] for s in starts])

    def encode(self, xw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import torch

        with torch.no_grad():
            f_p, f_m, _, _ = self.model.encoder(torch.from_numpy(xw))
        return f_m.mean(1).numpy(), f_p.numpy()

    def features(self, canon: Motion, stride: int) -> tuple[np.ndarray, np.ndarray]:
        return self.encode(self.windows(canon, stride))


def motion_descriptor(canon: Motion) -> np.ndarray:
    """A fixed-length description of a canonical clip for the classifiers: per joint the
    temporal mean and std of its 6-D rotation, the root channels' mean and std, and per
    joint the mean speed and mean height above the root (FK, metres)."""
    f = motion_to_features(canon, 1.0)
    pos = canon.positions()
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1).mean(0) * canon.fps if len(pos) > 1 else np.zeros(pos.shape[1])
    height = (pos[..., 1] - pos[:, :1, 1]).mean(0)
    return np.concatenate([f.mean(0), f.std(0), speed, height]).astype(np.float32)


class Classifier:
    """Softmax regression on standardised :func:`motion_descriptor` vectors (torch, L2)."""

    def __init__(self, classes: list[str]):
        self.classes = list(classes)

    def fit(self, x: np.ndarray, y: np.ndarray, *, weight_decay: float = 1e-3, steps: int = 300, seed: int = 0):
        import torch

        self.mean, self.std = x.mean(0), x.std(0) + 1e-6
        xt = torch.from_numpy(((x - self.mean) / self.std).astype(np.float32))
        yt = torch.from_numpy(y.astype(np.int64))
        g = torch.Generator().manual_seed(seed)
        w = torch.nn.Linear(x.shape[1], len(self.classes))
        with torch.no_grad():
            w.weight.normal_(0, 0.01, generator=g)
            w.bias.zero_()
        opt = torch.optim.LBFGS(w.parameters(), max_iter=steps, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = torch.nn.functional.cross_entropy(w(xt), yt) + weight_decay * (w.weight ** 2).sum()
            loss.backward()
            return loss

        opt.step(closure)
        self.w = w.weight.detach().numpy().T.copy()
        self.b = w.bias.detach().numpy().copy()
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.argmax(((x - self.mean) / self.std) @ self.w + self.b, axis=-1)

    def accuracy(self, x: np.ndarray, y: np.ndarray) -> float:
        return float(np.mean(self.predict(x) == y)) if len(y) else float("nan")


@dataclass
class Classifiers:
    style: Classifier
    action: Classifier
    style_heldout_acc: float
    action_heldout_acc: float
    windows: int
    library: list = field(repr=False, default_factory=list)


def build_classifiers(cfg: EvalConfig, seed: int = 0) -> Classifiers:
    """Style and action classifiers on the style library: the operators applied to the
    bundled DeepMimic clips (and, with ``include_zeroad``, the 0 A.D. biped walks, runs and
    idles of the shared data, ``classifier_cap`` per action), 60-frame windows; accuracy
    on held-out source clips (``style_library.split``)."""
    from motions_training.style_data import _cap_per_action
    from motions_training.style_library import build_style_library, load_default_sources, split

    srcs = load_default_sources(paths.data_dir(), include=("deepmimic",))
    shared = REPO.parent / "shared" / "data"
    if cfg.include_zeroad and shared.is_dir():
        srcs += _cap_per_action(load_default_sources(shared, include=("zeroad",),
                                                     zeroad_actions=("walk", "run", "idle")), cfg.classifier_cap, seed)
    elif not cfg.include_zeroad:
        keep = {"walk", "run", "jump"}
        srcs = [s for s in srcs if s[1] in keep]
        srcs = _cap_per_action(srcs, cfg.classifier_cap, seed)
    # the spearman's idle (the human idle source) stands for idle when 0 A.D. bipeds are absent
    if not any(a == "idle" for _, a, _ in srcs):
        srcs.append((load_source(SOURCES["human_idle"]), "idle", "spearman/idle"))
    lib = build_style_library(srcs, window=60, stride=30, styles=cfg.classifier_styles, intensities=(1.0,), seed=seed)
    if not lib:
        raise EvalError("the classifiers' style library is empty")
    train, test = split(lib, 0.2, seed=seed)
    styles = sorted({s.style for s in lib})
    actions = sorted({s.action for s in lib})
    xd = {id(s): motion_descriptor(s.motion) for s in lib}

    def arr(ss, names, attr):
        return (np.stack([xd[id(s)] for s in ss]), np.array([names.index(getattr(s, attr)) for s in ss]))

    xs, ys = arr(train, styles, "style")
    xa, ya = arr(train, actions, "action")
    sc = Classifier(styles).fit(xs, ys, seed=seed)
    ac = Classifier(actions).fit(xa, ya, seed=seed)
    ts = arr(test, styles, "style") if test else (np.zeros((0, xs.shape[1])), np.zeros(0, int))
    ta = arr(test, actions, "action") if test else (np.zeros((0, xa.shape[1])), np.zeros(0, int))
    return Classifiers(sc, ac, sc.accuracy(*ts), ac.accuracy(*ta), len(lib), lib)


def _window_descriptors(canon: Motion, window: int = 60, stride: int = 30) -> np.ndarray:
    w = min(window, canon.num_frames)
    return np.stack([motion_descriptor(canon.slice(s, s + w)) for s in range(0, canon.num_frames - w + 1, stride)])


def _looped(m: Motion, frames: int) -> Motion:
    """``m`` repeated end to end up to ``frames`` frames (reference windows of a short clip)."""
    reps = -(-frames // m.num_frames)
    return Motion(m.skeleton, np.concatenate([m.local_rot] * reps)[:frames],
                  np.concatenate([m.root_pos] * reps)[:frames], m.fps, m.name)


def _bootstrap_fmd(gen_by_sample: list[np.ndarray], ref: np.ndarray, draws: int, rng) -> tuple[float, float]:
    from motions_training.metrics import frechet_distance

    pooled = np.concatenate(gen_by_sample)
    full = frechet_distance(pooled, ref)
    if len(gen_by_sample) < 2:
        return full, 0.0
    vals = []
    for _ in range(draws):
        idx = rng.integers(0, len(gen_by_sample), len(gen_by_sample))
        vals.append(frechet_distance(np.concatenate([gen_by_sample[i] for i in idx]), ref))
    return full, float(np.std(vals))


def evaluate_samples(cfg: EvalConfig, out: Path, style_model: Path, prompts: list[Prompt],
                     clf: Classifiers, progress=None) -> list[dict]:
    """One row per (method, source, prompt) with every metric's mean and std."""
    from motions_runtime.bodyparts import body_parts
    from motions_training import metrics as M

    from motions_training.style_ops import get_style

    feat = StyleFeatures(style_model)
    rng = np.random.default_rng(cfg.seed)
    # fallback style references: the library windows of each style (E's f_p)
    library_ref = {}
    for st in {p.style for p in prompts}:
        wins = [s.motion for s in clf.library if s.style == st]
        if not wins:
            raise EvalError(f"the classifiers' library has no {st} windows")
        library_ref[st] = feat.encode(np.stack([feat.stats.normalize(motion_to_features(m, 1.0)).astype(np.float32)
                                                for m in wins]))[1]
    rows = []
    total = len(cfg.sources) * len(cfg.methods) * len(prompts)
    for s_key in cfg.sources:
        src = SOURCES[s_key]
        motion = load_source(src)
        sk = motion.skeleton
        unit = character_length(sk)
        canon_src = to_canonical(motion)
        looped = _looped(canon_src, canon_src.num_frames + feat.window)
        content_ref = feat.features(looped, stride=2)[0]
        # the ground truth of style fidelity: the style operator applied to the (canonical)
        # source itself, so style FMD asks "is this the source, in that style?"
        style_ref, style_ref_kind = {}, {}
        for st in {p.style for p in prompts}:
            op = get_style(st)
            try:
                params = op.sample_params(np.random.default_rng(cfg.seed)) if op.sample_params is not None else {}
                style_ref[st] = feat.features(op(looped, 1.0, **params), stride=2)[1]
                style_ref_kind[st] = "styled source"
            except MotionsError as e:
                log.warning("%s: the %s operator cannot style the canonical source (%s); style FMD uses the "
                            "library's %s windows", s_key, st, e, st)
                style_ref[st], style_ref_kind[st] = library_ref[st], "library windows"
        src_feat = motion_to_features(motion, unit)
        feet = body_parts(sk).feet
        ai = clf.action.classes.index(src.action) if src.action in clf.action.classes else -1
        for meth in cfg.methods:
            for p in prompts:
                path = out / "samples" / s_key / meth / f"{p.key.replace('/', '-')}.npz"
                with np.load(path) as z:
                    ms = _motions_from(z, sk, 30.0)
                canon = [to_canonical(m) for m in ms]
                c_feats, s_feats, per = [], [], {k: [] for k in ("glo_d", "loc_d", "style_acc", "content_acc",
                                                                "foot_skating", "jitter")}
                gen_feats = [motion_to_features(m, unit) for m in ms]
                for m, c, g in zip(ms, canon, gen_feats):
                    cf, sf = feat.features(c, stride=10)
                    c_feats.append(cf)
                    s_feats.append(sf)
                    per["glo_d"].append(M.global_diversity(g, src_feat))
                    per["loc_d"].append(M.local_diversity(g, src_feat))
                    d = _window_descriptors(c)
                    si = clf.style.classes.index(p.style)
                    per["style_acc"].append(float(np.mean(clf.style.predict(d) == si)))
                    per["content_acc"].append(float(np.mean(clf.action.predict(d) == ai)))
                    per["foot_skating"].append(M.foot_skating(m, feet))
                    per["jitter"].append(M.jitter(m))
                row = {"method": meth, "source": s_key, "human": src.human, "prompt": p.key, "style": p.style,
                       "prompt_kind": p.kind, "samples": len(ms), "frames": ms[0].num_frames,
                       "style_reference": style_ref_kind[p.style]}
                row["content_fmd"], row["content_fmd_std"] = _bootstrap_fmd(c_feats, content_ref, 10, rng)
                row["style_fmd"], row["style_fmd_std"] = _bootstrap_fmd(s_feats, style_ref[p.style], 10, rng)
                for k, v in per.items():
                    row[k], row[k + "_std"] = float(np.mean(v)), float(np.std(v))
                row["coverage"] = M.coverage(gen_feats, src_feat)
                rows.append(row)
                if progress:
                    progress(len(rows), total)
    return rows


# ============================================================================ ranking & report


def mean_ranks(rows: list[dict], methods: list[str]) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """Per (source, prompt) group and ranked metric, rank the methods (1 = best, ties share
    the mean rank); returns (mean over everything, mean per metric) per method."""
    groups: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        groups.setdefault((r["source"], r["prompt"]), {})[r["method"]] = r
    per_metric = {m: {k: [] for k in RANKED} for m in methods}
    for g in groups.values():
        present = [m for m in methods if m in g]
        for k, sign in RANKED.items():
            vals = np.array([-sign * g[m][k] for m in present], dtype=np.float64)   # lower = better
            if not np.all(np.isfinite(vals)):
                continue
            order = vals.argsort(kind="stable")
            ranks = np.empty(len(vals))
            ranks[order] = np.arange(1, len(vals) + 1)
            for v in np.unique(vals):                       # ties share the mean rank
                ranks[vals == v] = ranks[vals == v].mean()
            for m, rk in zip(present, ranks):
                per_metric[m][k].append(float(rk))
    by_metric = {m: {k: float(np.mean(v)) for k, v in d.items() if v} for m, d in per_metric.items()}
    overall = {m: float(np.mean([x for v in d.values() for x in v])) if any(d.values()) else float("nan")
               for m, d in per_metric.items()}
    return overall, by_metric


def bootstrap_best(rows: list[dict], methods: list[str], n: int = 1000, seed: int = 0) -> dict[str, float]:
    """How robust the winner of :func:`mean_ranks` is: the fraction of ``n`` resamplings of
    the (source, prompt) groups, with replacement, in which each method has the lowest
    mean rank (ties count for every tied method)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["method"] in methods:
            groups.setdefault((r["source"], r["prompt"]), []).append(r)
    keys = sorted(groups)
    rng = np.random.default_rng(seed)
    wins = dict.fromkeys(methods, 0)
    for _ in range(n):
        pick = rng.integers(0, len(keys), len(keys))
        sample = [r | {"prompt": f"{r['prompt']}#{i}"} for i, k in enumerate(pick) for r in groups[keys[k]]]
        ranks, _ = mean_ranks(sample, methods)
        best = min(ranks.values())
        for m, v in ranks.items():
            wins[m] += v == best
    return {m: w / n for m, w in wins.items()}


_LABELS = {"content_fmd": "Content FMD ↓", "style_fmd": "Style FMD ↓", "glo_d": "Glo-D ↑", "loc_d": "Loc-D ↑",
           "style_acc": "Style acc ↑", "content_acc": "Content acc ↑", "foot_skating": "Foot skating ↓",
           "coverage": "Coverage", "jitter": "Jitter"}


def source_reference(cfg: EvalConfig) -> dict[str, dict]:
    """Per source, the physical metrics of the source clip itself (the scale against which
    the samples' foot skating and jitter read)."""
    from motions_runtime.bodyparts import body_parts
    from motions_training import metrics as M

    out = {}
    for s_key in cfg.sources:
        src = SOURCES[s_key]
        m = load_source(src)
        out[s_key] = {"human": src.human, "foot_skating": M.foot_skating(m, body_parts(m.skeleton).feet),
                      "jitter": M.jitter(m)}
    return out


def summary_table(rows: list[dict], methods: list[str], human: bool, reference: dict | None = None) -> list[str]:
    """Markdown lines: methods × metrics for human (or non-human) sources, mean ± std
    over the (source, prompt) rows (FMD) or over all samples (per-sample metrics); last, the
    source clips' own foot skating and jitter (``reference``, from :func:`source_reference`)."""
    cols = list(METRICS)
    lines = ["| method | " + " | ".join(_LABELS[c] for c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for m in methods:
        rs = [r for r in rows if r["method"] == m and r["human"] == human]
        if not rs:
            continue
        cells = []
        for c in cols:
            v = np.array([r[c] for r in rs], dtype=float)
            if c + "_std" in rs[0] and not c.endswith("fmd"):
                # pooled over samples: total variance = mean within-row var + var of row means
                sd = np.sqrt(np.mean([r[c + "_std"] ** 2 for r in rs]) + v.var())
            else:
                sd = v.std()
            cells.append(f"{v.mean():.3g} ± {sd:.2g}")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    refs = [r for r in (reference or {}).values() if r["human"] == human]
    if refs:
        cells = [(f"{np.mean([r[c] for r in refs]):.3g} ± {np.std([r[c] for r in refs]):.2g}"
                  if c in ("foot_skating", "jitter") else "") for c in cols]
        lines.append("| *source clips* | " + " | ".join(cells) + " |")
    return lines


def write_report(rows: list[dict], ranks: dict, by_metric: dict, cfg: EvalConfig, docs: Path, command: str,
                 extras: dict, pictures: dict[str, str], stem: str = "results") -> tuple[Path, Path]:
    docs.mkdir(parents=True, exist_ok=True)
    methods = [m for m in cfg.methods]
    js = {"command": command, "config": cfg.to_dict(), "ranked_metrics": RANKED, "rows": rows,
          "mean_rank": ranks, "mean_rank_by_metric": by_metric, **extras}
    jpath, mpath = docs / f"{stem}.json", docs / f"{stem}.md"
    tmp = jpath.with_name(jpath.name + ".tmp")
    tmp.write_text(json.dumps(js, indent=1) + "\n")
    os.replace(tmp, jpath)
    best = min(ranks, key=lambda m: ranks[m])
    jobs = [j for j in extras.get("jobs", []) if j.get("trained_now", True)] or extras.get("jobs", [])
    L = [f"# Evaluation: Table 1 on our data ({stem})", "",
         "Produced by:", "", "```", command, "```", "",
         f"Machine: {extras.get('machine', '')}. Wall time of this call {extras.get('seconds', 0) / 60:.1f} min; "
         f"training and sampling, summed over the {len(jobs)} model jobs (run {cfg.workers} at a time): "
         f"{sum(j['train_seconds'] for j in jobs) / 60:.1f} min training, "
         f"{sum(j['sample_seconds'] for j in jobs) / 60:.1f} min sampling.", "",
         "Protocol (`training/evaluate.py` docstring): sources " + ", ".join(f"`{s}`" for s in cfg.sources)
         + f"; styles {', '.join(cfg.styles)} × prompts {', '.join(cfg.prompt_kinds)}; N = {cfg.samples} samples "
         f"per (source, prompt) of {cfg.length_factor:g}× the source length, seed {cfg.seed}, DDIM "
         f"{cfg.sample_steps} steps; every model trained {cfg.steps} steps (batch {cfg.batch}, preset "
         f"`{cfg.model}`, cap {cfg.max_minutes} min).", "",
         f"Classifiers (style library, {extras.get('classifier_windows', 0)} windows): style held-out accuracy "
         f"{extras.get('style_classifier_heldout_acc', float('nan')):.3f} over {extras.get('style_classes', 0)} styles, "
         f"action held-out accuracy {extras.get('action_classifier_heldout_acc', float('nan')):.3f} over "
         f"{extras.get('action_classes', 0)} actions.", ""]
    for human, title in ((True, "Human (canonical) sources"), (False, "Non-human sources")):
        if any(r["human"] == human for r in rows):
            L += [f"## {title}", ""] + summary_table(rows, methods, human, extras.get("source_reference")) + [""]
    L += ["## Mean rank (lower = better)", "",
          "Per (source, prompt) group and metric the methods are ranked; ranks are averaged over groups and "
          "the ranked metrics (" + ", ".join(_LABELS[k] for k in RANKED) + ").", "",
          "| method | mean rank | " + " | ".join(_LABELS[k] for k in RANKED) + " |",
          "|---" * (len(RANKED) + 2) + "|"]
    for m in sorted(ranks, key=lambda m: ranks[m]):
        L.append(f"| {m} | {ranks[m]:.2f} | " + " | ".join(f"{by_metric[m].get(k, float('nan')):.2f}"
                                                           for k in RANKED) + " |")
    L += ["", f"Best balance: **{best}**.", ""]
    vs, vs_by = extras.get("mean_rank_vs_baselines") or {}, extras.get("mean_rank_vs_baselines_by_metric") or {}
    if vs:
        L += ["Ours against the baselines only (ranks 1..%d, the comparison of the paper's Table 1):" % len(vs), "",
              "| method | mean rank | " + " | ".join(_LABELS[k] for k in RANKED) + " |",
              "|---" * (len(RANKED) + 2) + "|"]
        for m in sorted(vs, key=lambda m: vs[m]):
            L.append(f"| {m} | {vs[m]:.2f} | " + " | ".join(f"{vs_by[m].get(k, float('nan')):.2f}"
                                                          for k in RANKED) + " |")
        win = min(vs, key=lambda m: vs[m])
        boot = extras.get("vs_baselines_bootstrap_best") or {}
        L += ["", f"Best balance against the baselines: **{win}**"
              + (f" (best in {100 * boot[win]:.0f} % of 1000 resamplings of the (source, prompt) groups)"
                 if win in boot else "") + ".", ""]
    if pictures:
        L += ["## Contact sheets", ""]
        for m, p in pictures.items():
            L += [f"{m}: ![{m}]({p})", ""]
    L += ["What the metrics mean, the choices behind them and what we tried: `docs/evaluation.md`.", ""]
    if extras.get("discussion"):
        L += ["## Discussion", "", extras["discussion"], ""]
    tmp = mpath.with_name(mpath.name + ".tmp")
    tmp.write_text("\n".join(L) + "\n")
    os.replace(tmp, mpath)
    return mpath, jpath


def contact_sheets(cfg: EvalConfig, out: Path, docs: Path, prompts: list[Prompt], stem: str) -> dict[str, str]:
    """One PNG per method: the source and two samples for the first source and prompt."""
    from motions_training.contact_sheet import contact_sheet

    s_key, p = cfg.sources[0], prompts[0]
    motion = load_source(SOURCES[s_key])
    pics = {}
    for meth in cfg.methods:
        path = out / "samples" / s_key / meth / f"{p.key.replace('/', '-')}.npz"
        with np.load(path) as z:
            ms = _motions_from(z, motion.skeleton, 30.0)
        png = docs / f"{stem}-{meth}.png"
        contact_sheet([("source", motion)] + [(f"{meth} #{i}", m) for i, m in enumerate(ms[:2])], png,
                      title=f"{meth}: {s_key}, prompt {p.key}" + (f" ({p.text!r})" if p.text else ""))
        pics[meth] = png.name
    return pics


def evaluate(cfg: EvalConfig, out: Path, docs: Path, style_model: Path, command: str, stem: str = "results",
             discussion: str = "") -> dict:
    """The whole protocol: prepare, train and sample (resumable), measure, rank, report."""
    from tqdm import tqdm

    for s in cfg.sources:
        if s not in SOURCES:
            raise EvalError(f"unknown source {s!r}; known: {sorted(SOURCES)}")
    for m in cfg.methods:
        if m not in METHODS:
            raise EvalError(f"unknown method {m!r}; known: {sorted(METHODS)}")
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    info = prepare(cfg, out, style_model)
    prompts = build_prompts(cfg)
    jobs = plan_jobs(cfg, prompts, info)
    bar = tqdm(total=len(jobs), desc="train + sample", unit="model", dynamic_ncols=True, disable=None)
    job_log = run_jobs(jobs, cfg, out, style_model, progress=lambda i, n, d: bar.update(1))
    bar.close()
    if job_log:
        with open(out / "jobs.jsonl", "a", encoding="utf-8") as f:
            for d in job_log:
                f.write(json.dumps(d) + "\n")
    clf = build_classifiers(cfg, cfg.seed)
    bar = tqdm(total=len(cfg.sources) * len(cfg.methods) * len(prompts), desc="metrics", unit="row",
               dynamic_ncols=True, disable=None)
    rows = evaluate_samples(cfg, out, style_model, prompts, clf, progress=lambda i, n: bar.update(1))
    bar.close()
    ranks, by_metric = mean_ranks(rows, list(cfg.methods))
    trio = [m for m in BASELINE_SET if m in cfg.methods]
    vs_base, vs_base_by_metric = mean_ranks(rows, trio) if len(trio) > 1 else ({}, {})
    vs_base_boot = bootstrap_best(rows, trio, seed=cfg.seed) if len(trio) > 1 else {}
    pics = contact_sheets(cfg, out, docs, prompts, stem)
    jobs_all = [json.loads(line) for line in (out / "jobs.jsonl").read_text().splitlines()] \
        if (out / "jobs.jsonl").exists() else []
    extras = {"prompts": {p.key: {"text": p.text, **info.get(p.key, {})} for p in prompts},
              "classifier_windows": clf.windows, "style_classifier_heldout_acc": clf.style_heldout_acc,
              "action_classifier_heldout_acc": clf.action_heldout_acc, "style_classes": len(clf.style.classes),
              "action_classes": len(clf.action.classes), "jobs": jobs_all, "seconds": time.perf_counter() - t0,
              "machine": f"{os.cpu_count()} CPU cores", "discussion": discussion,
              "source_reference": source_reference(cfg), "mean_rank_vs_baselines": vs_base, "mean_rank_vs_baselines_by_metric": vs_base_by_metric,
              "vs_baselines_bootstrap_best": vs_base_boot}
    write_report(rows, ranks, by_metric, cfg, docs, command, extras, pics, stem)
    return {"rows": rows, "mean_rank": ranks, "mean_rank_by_metric": by_metric, **extras}


# ============================================================================ CLI


def main(argv: list[str] | None = None) -> int:
    """``motions-eval``: the Table-1 protocol (``--quick``: the CI-sized version)."""
    import argparse

    ap = argparse.ArgumentParser(prog="motions-eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny models, two sources, two prompts, two samples (CI)")
    ap.add_argument("--out", type=Path, default=None, help="work folder (default runs/eval or runs/eval-quick)")
    ap.add_argument("--docs", type=Path, default=None, help="where results.md/json and the PNGs go (default docs/)")
    ap.add_argument("--stem", default=None, help="report file stem (default results, results-quick for --quick)")
    ap.add_argument("--style-model", type=Path, default=REPO / "models" / "style" / "model.safetensors")
    ap.add_argument("--sources", nargs="+", default=None, choices=sorted(SOURCES))
    ap.add_argument("--methods", nargs="+", default=None, choices=sorted(METHODS))
    ap.add_argument("--styles", nargs="+", default=None)
    ap.add_argument("--steps", type=int, default=None, help="training steps per model (every method)")
    ap.add_argument("--samples", type=int, default=None, help="N samples per (source, prompt)")
    ap.add_argument("--sample-steps", type=int, default=None)
    ap.add_argument("--max-minutes", type=float, default=None, help="wall-clock cap per model")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--discussion", type=Path, default=None, help="a markdown file appended as the discussion")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    cfg = QUICK if args.quick else EvalConfig()
    over = {k: v for k, v in {"sources": args.sources and tuple(args.sources),
                              "methods": args.methods and tuple(args.methods),
                              "styles": args.styles and tuple(args.styles), "steps": args.steps,
                              "samples": args.samples, "sample_steps": args.sample_steps,
                              "max_minutes": args.max_minutes, "workers": args.workers,
                              "threads": args.threads}.items() if v is not None}
    cfg = replace(cfg, **over)
    out = args.out or REPO / "runs" / ("eval-quick" if args.quick else "eval")
    docs = args.docs or REPO / "docs"
    stem = args.stem or ("results-quick" if args.quick else "results")
    command = "motions-eval " + shlex.join(argv if argv is not None else sys.argv[1:])
    try:
        import torch

        torch.set_num_threads(cfg.threads if cfg.workers <= 1 else 1)
        discussion = args.discussion.read_text() if args.discussion else ""
        res = evaluate(cfg, out, docs, args.style_model, command, stem, discussion)
    except MotionsError as e:
        print(f"motions-eval: error: {e}", file=sys.stderr)
        return 2
    for m in sorted(res["mean_rank"], key=lambda m: res["mean_rank"][m]):
        print(f"{m:>16}: mean rank {res['mean_rank'][m]:.2f}")
    print(f"wrote {docs / (stem + '.md')} and {docs / (stem + '.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
