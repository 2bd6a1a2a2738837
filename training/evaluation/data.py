"""Data preparation: source clips, motion prompts, the prompt conditioning (f_p, μ, σ) and
the SinMDM / GenMM style motions, computed once per work folder; sample files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motions_runtime import paths
from motions_runtime.canonical import canonical_skeleton
from motions_runtime.features import features_to_motion, motion_to_features
from motions_runtime.fileio import atomic_path
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

from motions_training.evaluation.protocol import EvalConfig, EvalError, Prompt, Source, build_prompts, probe_prompts

#: the canonical frame rate every source is resampled to
FPS = 30.0


def resolve(p: str | Path) -> Path:
    """A path relative to the repository (absolute paths unchanged): ``paths.project_path``."""
    return paths.project_path(p)


def load_source(src: Source) -> Motion:
    """The source clip at 30 fps: canonical for human sources, the character's own
    skeleton otherwise."""
    from motions_runtime.formats import load_motion
    from motions_runtime.retarget import retarget_to_canonical

    m = load_motion(resolve(src.file), src.animation)
    if src.human:
        m = retarget_to_canonical(m)
    return m.resample(FPS).replace(name=src.key)


def to_canonical(motion: Motion) -> Motion:
    """Generated or source motion in the canonical space, the same way for every method
    (a non-human source, e.g. the chicken, too: the human-motion check is skipped)."""
    from motions_runtime.retarget import retarget_to_canonical

    if motion.skeleton.names == canonical_skeleton().names:
        return motion
    return retarget_to_canonical(motion, human_check=False)


def motion_prompt(style: str, seed: int = 0) -> Motion:
    """The motion prompt of ``style``: the operator applied to the DeepMimic walker's
    forward walk, its first 60-frame window."""
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.retarget import retarget_to_canonical
    from motions_training.style_library import build_style_library

    walker = retarget_to_canonical(read_deepmimic(paths.data_dir() / "human/deepmimic/walker/0walk_forward.txt"))
    lib = build_style_library([walker.resample(FPS)], window=60, stride=60, styles=[style], intensities=(1.0,),
                              seed=seed)
    if not lib:
        raise EvalError(f"no {style} prompt window could be built")
    return lib[0].motion.replace(name=f"{style}-prompt")


def all_prompts(cfg: EvalConfig) -> list[Prompt]:
    """The protocol's prompts and the probe study's, each key once."""
    seen: dict[str, Prompt] = {}
    for p in build_prompts(cfg) + (probe_prompts(cfg) if cfg.probe_species or cfg.probe_bundles else []):
        seen.setdefault(p.key, p)
    return list(seen.values())


def prepare(cfg: EvalConfig, out: Path, style_model: Path) -> dict:
    """Prompt bank, prompt conditioning (f_p, μ, σ) and the style motions of SinMDM and
    GenMM, once, in ``out/protocol.npz`` + ``out/prompts.npz``; returns per prompt key
    where its style motion came from (``style_motion``, ``retrieved_style``)."""
    import torch

    from motions_training.encoders import MiniLMEfficientNetEncoder
    from motions_training.style_model import load_checkpoint
    from motions_training.style_model import style_norm
    from motions_training.train_character import PromptSet, build_prompt_set, default_prompt_sources

    out.mkdir(parents=True, exist_ok=True)
    sm, sextra = load_checkpoint(style_model)
    sm.eval()
    stats = style_norm(sextra, style_model)
    enc = MiniLMEfficientNetEncoder()
    if not (out / "prompts.npz").exists():
        build_prompt_set(sm, stats, default_prompt_sources(paths.data_dir()), enc, seed=cfg.seed).save(out / "prompts.npz")
    ps = PromptSet.load(out / "prompts.npz")
    canon = canonical_skeleton()
    arrays, info = {}, {}
    for p in all_prompts(cfg):
        if p.kind == "motion":
            m = motion_prompt(p.style, cfg.seed)
            x = stats.normalize(motion_to_features(m, 1.0)).astype(np.float32)
            with torch.no_grad():
                f_p, _, mu, sigma = sm.encoder(torch.from_numpy(x)[None])
            f_p, mu, sigma = f_p[0].numpy(), mu[0].numpy(), sigma[0].numpy()
            info[p.key] = {"style_motion": "prompt"}
        else:
            z = np.asarray(enc.encode_text([p.text]), np.float32)[0]
            f_p, mu, sigma = ps.bank.lookup(z)
            top = int(np.argmax(ps.bank.scores(z)))           # SinMDM / GenMM: the retrieved style motion
            m = features_to_motion(stats.denormalize(ps.x[top]), canon, FPS, 1.0).replace(name=f"bank-{top}")
            info[p.key] = {"style_motion": f"bank window {top} ({ps.bank.styles[top]})",
                           "retrieved_style": ps.bank.styles[top]}
            arrays[f"{p.key}|z"] = z
        arrays |= {f"{p.key}|f_p": f_p, f"{p.key}|mu": mu, f"{p.key}|sigma": sigma,
                   f"{p.key}|local_rot": m.local_rot, f"{p.key}|root_pos": m.root_pos}
    with atomic_path(out / "protocol.npz", suffix=".npz") as tmp:
        np.savez(tmp, **arrays)
    return info


def load_protocol(out: Path) -> tuple[dict, dict, dict]:
    """What :func:`prepare` wrote: per prompt key (f_p, μ, σ), the canonical style motion
    and, for text prompts, the text embedding z (384,)."""
    z = np.load(out / "protocol.npz")
    keys = sorted({k.split("|")[0] for k in z.files})
    canon = canonical_skeleton()
    cond = {k: (z[f"{k}|f_p"], z[f"{k}|mu"], z[f"{k}|sigma"]) for k in keys}
    style_motions = {k: Motion(canon, z[f"{k}|local_rot"], z[f"{k}|root_pos"], FPS, k) for k in keys}
    text_z = {k: z[f"{k}|z"] for k in keys if f"{k}|z" in z.files}
    return cond, style_motions, text_z


def sample_path(out: Path, source: str, method: str, prompt_key: str) -> Path:
    """Where the samples of (source, method, prompt) live."""
    return out / "samples" / source / method / f"{prompt_key.replace('/', '-')}.npz"


def save_samples(path: Path, ms: list[Motion]) -> None:
    """Write clips of one length and skeleton as stacked arrays (atomically)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, local_rot=np.stack([m.local_rot for m in ms]).astype(np.float32),
                            root_pos=np.stack([m.root_pos for m in ms]).astype(np.float32))


def load_samples(path: Path, skeleton: Skeleton, fps: float = FPS) -> list[Motion]:
    """The clips :func:`save_samples` wrote, on ``skeleton``."""
    with np.load(path) as z:
        return [Motion(skeleton, z["local_rot"][i], z["root_pos"][i], fps) for i in range(z["local_rot"].shape[0])]


def looped(m: Motion, frames: int) -> Motion:
    """``m`` repeated end to end up to ``frames`` frames (reference windows of a short clip)."""
    reps = -(-frames // m.num_frames)
    return Motion(m.skeleton, np.concatenate([m.local_rot] * reps)[:frames],
                  np.concatenate([m.root_pos] * reps)[:frames], m.fps, m.name)
