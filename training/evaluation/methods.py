"""How each method makes its samples: train (unless trained) and sample our TSD model and
its ablations, SinMDM and SinMDM*, GenMM and GenMM*, and the committed bundles (through
the numpy + onnxruntime runtime). Every call into the TSD model's sampling goes through
:func:`sample_tsd`."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motions_runtime.motion import Motion

from motions_runtime.errors import MotionsError
from motions_training.evaluation.data import FPS, load_protocol, load_source, resolve, save_samples, sample_path
from motions_training.evaluation.protocol import METHODS, PROBE_METHOD, REPO, SOURCES, EvalConfig, EvalError, Source


@dataclass(frozen=True)
class Job:
    """One trained model (or one training-free generation) and the prompts it samples."""

    source: str                  # a key of ``SOURCES``, or a bundle name for method "bundle"
    method: str                  # a key of ``METHODS``, ``PROBE_METHOD`` or "bundle"
    prompts: tuple[str, ...]     # prompt keys this job samples
    model_key: str               # sub-folder of the trained model


@dataclass(frozen=True)
class JobContext:
    """What every method needs: the job, the configuration, the work folder, the stage-1
    model, the source clip, the output length and the prepared prompt data."""

    job: Job
    cfg: EvalConfig
    out: Path
    style_model: Path
    src: Source
    motion: Motion
    frames: int
    cond: dict
    style_motions: dict
    text_z: dict

    @property
    def run(self) -> Path:
        return self.out / "models" / self.job.source / self.job.method / self.job.model_key

    def save(self, prompt_key: str, ms: list[Motion]) -> None:
        save_samples(sample_path(self.out, self.job.source, self.job.method, prompt_key), ms)


def model_frames(frames: int, model_fps: float) -> int:
    """The protocol's clip length (``frames`` at 30 fps) in frames of a model that runs at
    ``model_fps`` (``train_character.model_fps``: a character whose cycle is long or short
    is trained at another rate)."""
    return max(8, int(round(frames * float(model_fps) / FPS)))


def at_protocol_rate(ms: list[Motion], frames: int) -> list[Motion]:
    """Samples made at a model's own rate, resampled to the protocol's 30 fps and cut to
    ``frames`` frames (the last frame held where resampling leaves one short)."""
    out = []
    for m in ms:
        r = m.resample(FPS)
        if r.num_frames < frames:
            idx = np.minimum(np.arange(frames), r.num_frames - 1)
            r = r.replace(local_rot=r.local_rot[idx], root_pos=r.root_pos[idx],
                          joint_pos=r.joint_pos[idx] if r.translated else None)
        out.append(r if r.num_frames == frames else r.slice(0, frames))
    return out


def sample_tsd(model, ck, cond: tuple[np.ndarray, np.ndarray, np.ndarray], frames: int,
               cfg: EvalConfig) -> list[Motion]:
    """The evaluation's one call into the TSD model's sampling: ``cfg.samples`` clips of
    ``frames`` frames (at 30 fps; sampled at the model's own rate) for the conditioning
    (f_p, μ, σ), seed ``cfg.seed``, DDIM ``cfg.sample_steps`` steps, α = ``cfg.alpha``."""
    from motions_training.train_character import sample_character

    f_p, mu, sigma = cond
    ms = sample_character(model, ck, f_p, mu, sigma, frames=model_frames(frames, ck.spec.fps),
                          variations=cfg.samples, seed=cfg.seed, alpha=cfg.alpha, steps=cfg.sample_steps)
    return at_protocol_rate(ms, frames)


def train_config(cfg: EvalConfig, method: str):
    """The training budget of ``method``: the protocol's (steps, batch, cap, seed; the
    ablation switches of ``METHODS``), or the default preset for ``PROBE_METHOD``."""
    from motions_training.train_character import CharacterTrainConfig

    if method == PROBE_METHOD:
        base = CharacterTrainConfig()
        return CharacterTrainConfig(steps=cfg.probe_steps or base.steps, max_minutes=cfg.probe_minutes, seed=cfg.seed,
                                    checkpoint_every=10 ** 9)
    flags = {k: v for k, v in METHODS[method].items() if k != "kind"}
    return CharacterTrainConfig(model=cfg.model, steps=cfg.steps, batch=cfg.batch, max_minutes=cfg.max_minutes,
                                seed=cfg.seed, checkpoint_every=10 ** 9, log_every=25, **flags)


#: fields of a run's training config that do not change the model (bookkeeping)
_BOOKKEEPING = ("checkpoint_every", "log_every", "max_minutes")


def committed_run(src: Source, style_model: Path) -> Path | None:
    """The committed run ``models/characters/<species>-walk`` of a probe species when it was
    trained with the default preset (``CharacterTrainConfig()``, bookkeeping aside) on the
    same clip and stage-1 model; None otherwise."""
    import json
    from dataclasses import asdict

    from motions_training.train_character import CharacterTrainConfig

    run = REPO / "models" / "characters" / src.key.replace("_", "-")
    try:
        d = json.loads((run / "config.json").read_text())
    except (OSError, ValueError):
        return None
    from motions_training.evaluation.data import load_source
    from motions_training.train_character import model_fps

    want = {k: v for k, v in asdict(CharacterTrainConfig()).items() if k not in _BOOKKEEPING}
    try:  # fields added after the run was trained read as what it was trained with (LEGACY_TRAIN_FIELDS)
        trained = asdict(CharacterTrainConfig.from_dict(d.get("train") or {}))
    except MotionsError:
        return None
    got = {k: v for k, v in trained.items() if k not in _BOOKKEEPING}
    # the default's fps (None) is resolved from the clip; a run records what it was given
    clip = load_source(src)
    want["fps"], got["fps"] = model_fps(clip), model_fps(clip, got.get("fps"))
    same_clip = d.get("source") == {"file": src.file, "animation": src.animation}
    same_stage1 = (REPO / str(d.get("style_model", ""))).resolve() == Path(style_model).resolve()
    if got != want or not same_clip or not same_stage1:
        return None
    return run if (run / "model.safetensors").is_file() else None


def run_tsd(c: JobContext) -> float:
    """Train (unless trained, or a committed default-preset run of a probe species can be
    reused: ``cfg.probe_reuse``) and sample our TSD model; returns the time training ended."""
    import shutil

    from motions_training.style_model import load_checkpoint
    from motions_training.train_character import PromptSet, load_character_model, train_character

    reuse = committed_run(c.src, c.style_model) if c.job.method == PROBE_METHOD and c.cfg.probe_reuse else None
    if reuse is not None and not (c.run / "model.safetensors").exists():
        c.run.mkdir(parents=True, exist_ok=True)
        for name in ("config.json", "log.jsonl", "model.safetensors"):
            shutil.copy2(reuse / name, c.run / name)
        (c.run / "reused_from.txt").write_text(str(reuse.relative_to(REPO)) + "\n")
    if not (c.run / "model.safetensors").exists():
        train_character(c.run, c.motion, c.style_model, train_config(c.cfg, c.job.method),
                        prompts=PromptSet.load(c.out / "prompts.npz"),
                        source={"file": c.src.file, "animation": c.src.animation})
    sm, _ = load_checkpoint(c.style_model)
    model, extra = load_character_model(c.run / "model.safetensors", sm)
    t1 = time.perf_counter()
    for pk in c.job.prompts:
        c.save(pk, sample_tsd(model, extra, c.cond[pk], c.frames, c.cfg))
    return t1


def style_motion_on_character(c: JobContext) -> Motion:
    """The job's style motion (canonical; its prompts share it) on the character's skeleton
    (``retarget_from_canonical``; human sources are canonical already)."""
    style = c.style_motions[c.job.prompts[0]]
    if c.src.human:
        return style
    from motions_runtime.retarget import retarget_from_canonical

    return retarget_from_canonical(style, c.motion.skeleton)


def run_sinmdm(c: JobContext) -> float:
    """SinMDM (trained on the style motion, ILVR with the source) or SinMDM* (trained on the
    source, the same samples for every prompt)."""
    from motions_training.sinmdm import load_sinmdm, sample_sinmdm, train_sinmdm

    styled = METHODS[c.job.method]["kind"] == "sinmdm"
    if not (c.run / "model.safetensors").exists():
        train_on = style_motion_on_character(c) if styled else c.motion
        train_sinmdm(c.run, train_on, train_config(c.cfg, "sinmdm"),
                     source={"file": c.src.file, "animation": c.src.animation})
    model, extra = load_sinmdm(c.run / "model.safetensors")
    t1 = time.perf_counter()
    ms = sample_sinmdm(model, extra, frames=model_frames(c.frames, extra.spec.fps), variations=c.cfg.samples,
                       seed=c.cfg.seed, steps=c.cfg.sample_steps, reference=c.motion if styled else None,
                       ilvr_factor=c.cfg.ilvr_factor)
    ms = at_protocol_rate(ms, c.frames)
    for pk in c.job.prompts:
        c.save(pk, ms)
    return t1


#: GenMM with a guide: the coarsest initial guess is half the guide (the source), half noise
#: (with noise 1, the paper's start, the guide would be ignored; with 0 every seed is the same)
GUIDE_NOISE = 0.5


def run_genmm(c: JobContext) -> float:
    """GenMM (training-free): on the style motion with the source as the coarse guide
    (``genmm``), or on the source alone (``genmm_star``, the same samples for every
    prompt). Nothing is trained: the returned time is the start."""
    from motions_training.genmm import genmm_clips

    t1 = time.perf_counter()
    if METHODS[c.job.method]["kind"] == "genmm":
        ms = genmm_clips(style_motion_on_character(c), c.frames, c.cfg.samples, c.cfg.seed, guide=c.motion, fps=FPS,
                         noise=GUIDE_NOISE)
    else:
        ms = genmm_clips(c.motion, c.frames, c.cfg.samples, c.cfg.seed, fps=FPS)
    for pk in c.job.prompts:
        c.save(pk, ms)
    return t1


def bundle_source(name: str) -> Source:
    """The training clip of the committed bundle ``name`` (its manifest's ``character``),
    found under ``data/characters``."""
    import json

    d = json.loads((REPO / "models" / "bundles" / name / "manifest.json").read_text())
    ch = d.get("character") or {}
    hits = sorted((REPO / "data" / "characters").rglob(str(ch.get("source_file", ""))))
    if not ch.get("source_file") or not hits:
        raise EvalError(f"models/bundles/{name}/manifest.json: character.source_file "
                        f"{ch.get('source_file')!r} is not under data/characters")
    return Source(f"bundle:{name}", str(hits[0].relative_to(REPO)), ch.get("animation"), False, "walk")


def run_bundle(c: JobContext) -> float:
    """Sample a committed bundle as a user gets it (``motions_runtime``: the bundle's own
    style bank lookup of the prompt's text embedding, its ONNX denoiser, the manifest's
    default α), text prompts only."""
    from motions_runtime.bundle import verify_bundle
    from motions_runtime.onnx_session import Graph
    from motions_runtime.prompt_encoding import StyleCode
    from motions_runtime.style_bank import StyleBank
    from motions_runtime.stylize import resolve_settings, sample_motions

    manifest = verify_bundle(REPO / "models" / "bundles" / c.job.source)
    sb = manifest.style_bank
    with np.load(manifest.file(sb["file"]), allow_pickle=False) as d:
        bank = StyleBank.from_arrays({k: d[k] for k in d.files})
    settings = resolve_settings(manifest, frames=model_frames(c.frames, manifest.fps), variations=c.cfg.samples, seed=c.cfg.seed, alpha=None,
                                steps=c.cfg.sample_steps, sampler=None, eta=None, in_place=False)
    denoiser = Graph.from_manifest_entry(manifest.path, manifest.graphs["denoiser"])
    t1 = time.perf_counter()
    for pk in c.job.prompts:
        f_p, mu, sigma = bank.lookup(c.text_z[pk], k=int(sb["k"]), temperature=float(sb["temperature"]))
        c.save(pk, at_protocol_rate(sample_motions(manifest, denoiser, StyleCode(f_p, mu, sigma), c.motion.skeleton,
                                                   settings), c.frames))
    return t1


_RUNNERS = {"tsd": run_tsd, "sinmdm": run_sinmdm, "sinmdm_star": run_sinmdm, "genmm": run_genmm,
            "genmm_star": run_genmm, "bundle": run_bundle}


def job_kind(method: str) -> str:
    """``METHODS[method]["kind"]``; the probe study's methods are "tsd" and "bundle"."""
    if method == PROBE_METHOD:
        return "tsd"
    if method == "bundle":
        return "bundle"
    return METHODS[method]["kind"]


def job_source(job: Job) -> Source:
    """The source clip description of a job."""
    return bundle_source(job.source) if job.method == "bundle" else SOURCES[job.source]


def run_job(job: Job, cfg: EvalConfig, out: Path, style_model: Path) -> dict:
    """Train one model (unless already trained) and write its samples
    ``out/samples/<source>/<method>/<prompt>.npz``; returns the job's log entry (seconds
    training and sampling, steps done). Runs in a worker process."""
    import torch

    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    src = job_source(job)
    motion = load_source(src)
    cond, style_motions, text_z = load_protocol(out)
    c = JobContext(job, cfg, out, style_model, src, motion, int(round(cfg.length_factor * motion.num_frames)), cond,
                   style_motions, text_z)
    trained = (c.run / "model.safetensors").exists()
    t1 = _RUNNERS[job_kind(job.method)](c)
    sample_s = time.perf_counter() - t1
    clips = len(job.prompts) * cfg.samples if job_kind(job.method) in ("tsd", "bundle") else cfg.samples
    return {"source": job.source, "method": job.method, "model": job.model_key, "train_seconds": round(t1 - t0, 1),
            "sample_seconds": round(sample_s, 2), "clips": clips, "seconds_per_clip": round(sample_s / clips, 3),
            "steps": steps_done(c.run), "trained_now": not trained,
            "reused_run": _read_or_none(c.run / "reused_from.txt"), "train_cpu_seconds": train_cpu_seconds(c.run)}


def _read_or_none(path: Path) -> str | None:
    return path.read_text().strip() if path.is_file() else None


def train_cpu_seconds(run: Path) -> float | None:
    """CPU seconds of a run's training (its log's last ``cpu`` entry), None without one."""
    import json

    try:
        lines = (run / "log.jsonl").read_text().strip().splitlines()
        return float(json.loads(lines[-1])["cpu"]) if lines else None
    except (OSError, ValueError, KeyError):
        return None


def steps_done(run: Path) -> int:
    """Training steps of a run (its log's last entry; 0 when it has none)."""
    import json

    try:
        lines = (run / "log.jsonl").read_text().strip().splitlines()
        return int(json.loads(lines[-1])["step"]) if lines else 0
    except (OSError, ValueError, KeyError):
        return 0
