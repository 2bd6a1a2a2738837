"""The torch-free stylization pipeline (DESIGN §1 stage 4, §7, §9): a character file, a
bundle and a style prompt in, new named animations out.

``stylize(character, bundle, prompt, ...)`` → ``list[Motion]``, then
``write_outputs(character, motions, out.glb, ...)``. Steps 3-5 are the warm library API's
(``stylizer.Stylizer``: a bundle loaded once, ``generate`` in memory); ``stylize`` builds one
for the call:

1. read the character (``formats.character.load_character``: a glTF, or a BVH, DeepMimic or
   egg motion file); its skeleton must equal the bundle's
   (joint names and hierarchy, ``Skeleton.topology_diff``). Without a bundle, the first
   default bundle whose skeleton matches is used (:func:`find_bundle`);
2. verify the bundle (sha256 of every file, ``bundle.verify_bundle``) before any graph is
   loaded;
3. prompt → style code (f_p, μ, σ) (``prompt_encoding.PromptEncoder``), with a report of
   the styles it reached and its match strength (``StyleCode.report``, given to
   ``on_style``);
4. sample ``variations`` clips of ``frames`` frames in one batch with the one sampler
   (``diffusion.sample``, DDIM or DDPM over the manifest's schedule), the denoiser being
   ``denoiser.onnx`` with ``s = t`` and the α blend (paper §4.3) for every row; all random
   numbers come from one ``numpy.random.default_rng(seed)``, so a seed fixes the output
   bytes;
5. denormalise (``norm``) and decode each row with ``features.features_to_motion`` (the
   manifest's ``length_unit``; ``in_place`` keeps the root's horizontal position fixed at
   the rest pose's, the height still moves);
6. ``write_outputs``: a copy of the character with one new animation per variation
   (``formats.gltf.add_animations``: never the input file, atomic), a skeleton GLB of a
   motion-file character, or BVH files (``formats.character.write_character_outputs``:
   at the input's frame rate unless asked), optionally BVH files beside a ``.glb``.

Every sampler setting left as None comes from the manifest's ``sampler_defaults``; the
default length is twice the training clip (``character.source_frames``).

Engines (``engine``, :data:`ENGINES`): the above is the ``diffusion`` engine. When no bundle
fits the character (and none is given), ``auto`` (the default) takes the ``matching``
engine (``motions_runtime.matching``): GenMM variations of one of the character's clips in
the style profile the prompt reaches in the permissive style bank, feet planted the same
way; no training, no torch. ``diffusion`` without a bundle is refused, naming the commands
that train and export one (:func:`train_commands`).
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from motions_runtime import diffusion as dif
from motions_runtime import limits, paths
from motions_runtime.bundle import BundleError, Manifest, load_bundle_manifest, verify_bundle
from motions_runtime.errors import FormatError, MotionsError, SettingError, SkeletonError
from motions_runtime.features import FeatureLayout, features_to_motion
from motions_runtime.footplant import RootMotion, finish_clip
from motions_runtime.looping import circular, close_loop
from motions_runtime.motion import Motion
from motions_runtime.onnx_session import Graph, Optimization
from motions_runtime.prompt_encoding import Prompt, PromptKind, StyleCode
from motions_runtime.skeleton import Skeleton
from motions_runtime.spec import MIN_FRAMES  # the shortest clip generated (training's limit too)
from motions_runtime.style_bank import read_bank_arrays

log = logging.getLogger(__name__)

__all__ = [
    "ENGINES", "EngineChoice", "MIN_FRAMES", "MODELS_ENV", "NoBundleError", "Prompt", "StyleCode", "StylizeError",
    "bundle_info", "bundle_search_dirs", "check_bundle_id", "check_outputs_writable", "default_name", "find_bundle",
    "list_bundles", "output_paths", "stylize", "train_commands", "write_outputs",
]

#: Extra bundle folders (``os.pathsep``-separated): each is a bundle or holds bundles.
MODELS_ENV = paths.MODELS_ENV


class StylizeError(MotionsError):
    """Bad stylization settings (frames, alpha, steps, variations, output paths) or a
    character that no bundle fits."""


class NoBundleError(StylizeError):
    """No bundle fits the character's skeleton: the message lists the bundles searched and
    names the commands that make one (:func:`train_commands`)."""


#: ``stylize``'s engines: ``auto`` = diffusion where a bundle fits, else matching
ENGINES = ("auto", "matching", "diffusion")


def train_commands(character_file: str | os.PathLike, animation: str | None) -> str:
    """The command that gives a character a bundle: ``motions-train character CHAR
    --animation CLIP --out runs/<stem>-<clip> --bundle models/bundles/<stem>-<clip>`` (trains
    and exports; ``animation`` None: CLIP is a placeholder)."""
    import shlex

    stem = re.sub(r"[^a-z0-9]+", "-", Path(character_file).stem.lower()).strip("-") or "character"
    clip = re.sub(r"[^a-z0-9]+", "-", (animation or "").lower()).strip("-")
    run = f"runs/{stem}-{clip}" if clip else f"runs/{stem}"
    anim = shlex.quote(animation) if animation is not None else "CLIP"
    return (f"`motions-train character {shlex.quote(os.fspath(character_file))} --animation {anim} --out {run} "
            f"--bundle models/bundles/{run.split('/', 1)[1]}`")


@dataclass(frozen=True)
class EngineChoice:
    """Which engine made the clips and why, for the one line the CLI prints: ``engine``
    (``matching`` | ``diffusion``), ``bundle`` (the diffusion bundle, or the bank bundle of
    the matching engine), ``clip`` (the character's clip the matching engine varied),
    ``style`` (its profile), ``train`` (:func:`train_commands` for this character) and
    ``fallback`` (True: matching because no bundle fits; False: the engine asked for)."""

    engine: str
    bundle: Path | None
    train: str
    clip: str | None = None
    style: str | None = None
    fallback: bool = False
    detail: str | None = None  # a motion prompt's carried traits (matching.MEASURED_STYLE)

    def describe(self) -> str:
        """The one line the CLI prints."""
        if self.engine == "diffusion":
            return f"engine: diffusion (trained bundle {self.bundle.name if self.bundle else '?'})"
        why = "no trained bundle fits this character" if self.fallback else "as asked"
        bank = f", styles of {self.bundle.name}'s bank" if self.bundle is not None and not self.fallback else ""
        profile = (f"the style prompt's own measured traits ({self.detail})" if self.detail is not None
                   else f"the {self.style!r} profile")
        return (f"engine: matching ({why}; GenMM variations of its clip {self.clip!r} in {profile}{bank}, "
                f"no training); to train its diffusion model: {self.train}")


# --------------------------------------------------------------------------- bundles
def bundle_search_dirs() -> list[Path]:
    """Where default bundles are looked for, in order (:func:`motions_runtime.paths.bundle_dirs`):
    every entry of ``$MOTIONS_MODELS`` (``os.pathsep``-separated), then the bundles that
    ship with the package."""
    return paths.bundle_dirs()


def list_bundles(dirs: Sequence[str | os.PathLike] | None = None) -> list[Path]:
    """Bundle directories found in ``dirs`` (default :func:`bundle_search_dirs`): a dir
    that holds ``manifest.json`` is a bundle; otherwise its sub-directories that hold one
    are (sorted by name). Duplicates are dropped, the search order kept."""
    out, seen = [], set()
    for d in (bundle_search_dirs() if dirs is None else [Path(x) for x in dirs]):
        cands = [d] if (d / "manifest.json").is_file() else sorted(p for p in d.glob("*") if (p / "manifest.json").is_file())
        for p in cands:
            r = p.resolve()
            if r not in seen:
                seen.add(r)
                out.append(p)
    return out


def _skeleton_problems(character: Skeleton, bundle: Skeleton) -> list[str]:
    """Differences of names and hierarchy; [] when they match (joint order may differ)."""
    if character.same_topology(bundle):
        return []
    diff = bundle.topology_diff(character)
    return [] if diff == ["same joints in a different order"] else diff


def find_bundle(skeleton: Skeleton, character_file: str | None = None,
                dirs: Sequence[str | os.PathLike] | None = None, animation: str | None = None) -> Path:
    """The default bundle for a character: among :func:`list_bundles` those whose skeleton
    has the character's joint names and hierarchy; of several, the one trained on a file
    of the same name (``character.source_file``), else the first found.

    Raises:
        NoBundleError: none matches; the message lists the bundles searched and the
            commands that train one (:func:`train_commands` of ``character_file`` and
            ``animation``).
    """
    found = list_bundles(dirs)
    matches, seen = [], []
    for p in found:
        try:
            m = load_bundle_manifest(p)
            sk = m.build_skeleton()
        except SettingError:
            raise  # the user's environment, not this bundle: the one line names the variable
        except MotionsError as e:
            log.warning("%s: skipped (%s)", p, e)
            seen.append(f"{p.name} (unreadable)")
            continue
        seen.append(f"{p.name} ({sk.num_joints} joints, from {m.character.get('source_file')})")
        if not _skeleton_problems(skeleton, sk):
            matches.append((p, m))
    if not matches:
        where = ", ".join(str(d) for d in (bundle_search_dirs() if dirs is None else dirs))
        have = "; ".join(seen) if seen else "none"
        raise NoBundleError(f"no bundle fits this character's skeleton ({skeleton.num_joints} joints); "
                            f"bundles found in {where}: {have}. Pass --bundle DIR, use --engine matching (no "
                            f"training), or train one: {train_commands(character_file or 'CHAR.glb', animation)}")
    if character_file is not None:
        for p, m in matches:
            if m.character.get("source_file") == Path(character_file).name:
                return p
    if len(matches) > 1:
        log.info("several bundles fit; using %s (others: %s)", matches[0][0], [str(p) for p, _ in matches[1:]])
    return matches[0][0]


# --------------------------------------------------------------------------- names
def default_name(prompt: Prompt) -> str:
    """The default animation name of a prompt: ``stylized_`` + a slug of the text (or of
    the file's stem), lower case, runs of other characters as ``_``, at most 40
    characters: ``"old man"`` → ``stylized_old_man``, ``flower.jpg`` → ``stylized_flower``."""
    src = prompt.value if prompt.kind is PromptKind.TEXT else Path(prompt.value).name.split(".")[0]
    slug = re.sub(r"[^a-z0-9]+", "_", src.lower()).strip("_")[:40].strip("_")
    return f"stylized_{slug}" if slug else "stylized"


def output_paths(character_path: str | os.PathLike, out_path: str | os.PathLike,
                 bvh_path: str | os.PathLike | None, variations: int) -> tuple[Path, list[Path]]:
    """Check the output paths before any work: ``out`` a ``.glb`` or ``.bvh``
    (``formats.character.output_files``) in an existing folder, not the character file;
    BVH names ``<stem>_<i>.bvh`` per variation (the given name itself for one variation),
    none of them the input or the glb.

    Returns:
        (``out``, the extra BVH paths of ``bvh_path`` ([] without it)).
    """
    from motions_runtime.formats.character import output_files

    src, out = Path(character_path), Path(out_path)
    try:
        mains = output_files(out, variations)
    except FormatError as e:
        raise StylizeError(str(e)) from None
    if bvh_path is not None and out.suffix.lower() == ".bvh":
        raise StylizeError(f"{out}: the output is BVH already; drop --bvh {bvh_path}")
    if not out.parent.is_dir():
        raise StylizeError(f"{out}: the output folder {out.parent} does not exist")

    def same(a: Path, b: Path) -> bool:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))

    for m in mains:
        if same(m, src):
            raise StylizeError(f"{m}: the output is the input character; refusing to overwrite it")
    bvhs: list[Path] = []
    if bvh_path is not None:
        b = Path(bvh_path)
        if b.suffix.lower() != ".bvh":
            raise StylizeError(f"{b}: the BVH output must end in .bvh")
        if not b.parent.is_dir():
            raise StylizeError(f"{b}: the output folder {b.parent} does not exist")
        bvhs = [b] if variations == 1 else [b.with_name(f"{b.stem}_{i}{b.suffix}") for i in range(variations)]
        for p in bvhs:
            if same(p, src) or same(p, out):
                raise StylizeError(f"{p}: a BVH output would overwrite {src if same(p, src) else out}")
    return out, bvhs


def check_outputs_writable(character_path: str | os.PathLike, out_path: str | os.PathLike,
                           bvh_path: str | os.PathLike | None, names: Sequence[str]) -> tuple[Path, list[Path]]:
    """Everything about the outputs that can fail, checked before any sampling: the paths
    (:func:`output_paths`), that a file can be created in each output folder (a temporary
    file is made and removed), that every name in ``names`` is a valid animation name
    (UTF-8, no control characters) and that none clashes with an animation of the
    character. Returns what :func:`output_paths` returns."""
    from motions_runtime.fileio import check_writable
    from motions_runtime.formats.character import character_clip_names, output_files

    names = list(names)
    out, bvhs = output_paths(character_path, out_path, bvh_path, len(names))
    for n in names:
        _check_name(n)
    files = [*output_files(out, len(names)), *bvhs]
    for p in files:  # the name fits the file system, the writer's temporary file can be made
        try:
            check_writable(p)
        except OSError as e:
            raise StylizeError(f"{p}: cannot write the output there: {e.strerror or e}") from None
    for p in files:
        if p.exists() and (p.is_dir() or not os.access(p, os.W_OK)):
            raise StylizeError(f"{p}: exists and cannot be replaced")
    clash = sorted(set(names) & set(character_clip_names(character_path)))
    if clash:
        raise StylizeError(f"{character_path}: animation names {clash} already exist in the file (pass --name)")
    return out, bvhs


def _check_name(name: str) -> None:
    from motions_runtime import limits

    bad = limits.text_problem(name, limits.MAX_NAME_CHARS)
    if bad or not str(name).strip():
        raise StylizeError(f"animation name {str(name)[:40]!r} {bad or 'is empty'}")


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class SampleSettings:
    """Resolved sampling settings (every field set; see :func:`resolve_settings`)."""

    frames: int
    variations: int
    seed: int
    alpha: float
    steps: int
    sampler: dif.Sampler
    eta: float
    in_place: bool
    guidance: float = dif.DEFAULT_GUIDANCE


def _int(name: str, v, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise StylizeError(f"{name} must be an integer, got {v!r}")
    if v < lo:
        raise StylizeError(f"{name} must be >= {lo}, got {v}")
    return int(v)


def resolve_settings(manifest: Manifest, *, frames: int | None, variations: int, seed: int, alpha: float | None,
                     steps: int | None, sampler: str | dif.Sampler | None, eta: float | None,
                     in_place: bool, guidance: float | None = None) -> SampleSettings:
    """Validate the settings; None takes the manifest's value (``sampler_defaults``;
    frames: 2 × ``character.source_frames``)."""
    d = manifest.sampler_defaults
    frames = 2 * int(manifest.character["source_frames"]) if frames is None else frames
    frames = _int("frames", frames, MIN_FRAMES)
    if frames > limits.MAX_OUTPUT_FRAMES:
        raise StylizeError(f"frames must be <= {limits.MAX_OUTPUT_FRAMES} (docs/reliability.md), got {frames}")
    variations = _int("variations", variations, 1)
    if variations * frames > 4 * limits.MAX_OUTPUT_FRAMES:
        raise StylizeError(f"{variations} variations x {frames} frames is over the limit of "
                           f"{4 * limits.MAX_OUTPUT_FRAMES} frames in one batch (docs/reliability.md)")
    seed = _int("seed", seed, 0)
    alpha = float(d.alpha if alpha is None else alpha)
    if not (np.isfinite(alpha) and 0.0 <= alpha <= 1.0):
        raise StylizeError(f"alpha must be in [0, 1] (0 = content branch, 1 = stylized), got {alpha:g}")
    eta = float(d.eta if eta is None else eta)
    if not (np.isfinite(eta) and eta >= 0.0):
        raise StylizeError(f"eta must be >= 0, got {eta:g}")
    try:
        sampler = dif.Sampler(d.sampler if sampler is None else sampler)
    except ValueError:
        raise StylizeError(f"sampler must be one of {[s.value for s in dif.Sampler]}, got {sampler!r}") from None
    total = manifest.build_schedule().num_steps
    if steps is None:
        steps = d.chain_steps(sampler, total)
    steps = _int("steps", steps, 1)
    if steps > total:
        raise StylizeError(f"steps must be <= {total} (the schedule's length), got {steps}")
    guidance = float(d.guidance if guidance is None else guidance)
    if not (np.isfinite(guidance) and 0.0 <= guidance <= dif.MAX_GUIDANCE):
        raise StylizeError(f"guidance must be in [0, {dif.MAX_GUIDANCE:g}] (1 = none), got {guidance:g}")
    return SampleSettings(frames, variations, seed, alpha, steps, sampler, eta, bool(in_place), guidance)


# --------------------------------------------------------------------------- pipeline
def _load_character(path: Path):
    from motions_runtime.formats.character import load_character

    return load_character(path)


def _default_animation(character) -> str | None:
    """The clip the matching engine would vary (``matching.pick_clip``), None if none fits."""
    from motions_runtime.matching import pick_clip

    try:
        return pick_clip(character.animations).name
    except MotionsError:
        return None


def _resolve_bundle(character, character_path: Path, bundle_dir: str | os.PathLike | None,
                    expect_sha256: str | None = None) -> Manifest:
    path = Path(bundle_dir) if bundle_dir is not None else find_bundle(
        character.skeleton, os.fspath(character_path), animation=_default_animation(character))
    if not path.is_dir():
        raise BundleError(path, f"bundle directory not found (drop --bundle to use a fitting one or the matching "
                                f"engine, or train one: {train_commands(character_path, _default_animation(character))})")
    manifest = verify_bundle(path)  # sha256 of every file before anything is loaded
    check_bundle_id(manifest, expect_sha256)
    problems = _skeleton_problems(character.skeleton, manifest.build_skeleton())
    if problems:
        raise SkeletonError(f"{character_path}: the character's skeleton does not match bundle {manifest.name!r} "
                            f"({path}): " + "; ".join(problems[:12]) + (" ..." if len(problems) > 12 else ""))
    log.info("bundle %s (%s), verified %d files", manifest.name, path, len(manifest.files))
    return manifest


def check_bundle_id(manifest: Manifest, expect_sha256: str | None) -> None:
    """``BundleError`` unless the bundle's id (the sha256 of its manifest.json, which pins
    every file's sha256) is ``expect_sha256`` (hex, any case); None checks nothing."""
    if expect_sha256 is None:
        return
    want = str(expect_sha256).strip().lower()
    if not re.fullmatch(r"[0-9a-f]{64}", want):
        raise StylizeError(f"the expected bundle sha256 must be 64 hex digits, got {str(expect_sha256)[:70]!r}")
    if manifest.sha256 != want:
        raise BundleError(manifest.path / "manifest.json",
                          f"bundle id {manifest.sha256} is not the expected {want} (another or a changed bundle)")


def sample_motions(manifest: Manifest, denoiser: Graph, code: StyleCode, skeleton: Skeleton, settings: SampleSettings,
                   *, progress: Callable[[int, int], None] | None = None, names: Sequence[str] | None = None,
                   noise: np.ndarray | None = None, on_noise: Callable[[np.ndarray], None] | None = None,
                   loop: bool = False, init: np.ndarray | None = None, strength: float = 1.0) -> list[Motion]:
    """Sample ``settings.variations`` clips conditioned on ``code`` (steps 4-5 of the
    module docstring). ``skeleton`` must hold the bundle's joints in the bundle's order.

    The denoiser is called once per step on the whole batch: x_s (B, F, N·6+3) float32,
    s = t (B,) float32, f_p / mu / sigma (B, C) the code repeated, alpha (B,); with
    ``settings.guidance`` ≠ 1 on a batch of 2B, the first B rows at alpha 0
    (``diffusion.guided_denoiser``).

    The initial noise x_T is ``noise`` if given (B, F, D), else the first draw of
    ``numpy.random.default_rng(seed)``: ``standard_normal((B, F, D))`` float64, one draw for
    every variation; ``on_noise(x_T)`` is called with it before the first step.

    ``loop``: sample a loop (``looping.circular``: the clip is denoised as a circle) and
    close it (``looping.close_loop``): F + 1 frames, the last one the first again.

    ``init``: normalised features (B, F, D) to start from, noised to ``strength``
    (``diffusion.sample``; ``stylizer.matching_init`` makes them); None: pure noise.
    """
    layout = manifest.build_layout()
    if layout.num_joints != skeleton.num_joints:
        raise BundleError(manifest.path, f"feature layout has {layout.num_joints} joints, the skeleton {skeleton.num_joints}")
    schedule = manifest.build_schedule()
    norm = manifest.build_norm()
    if norm.dim != layout.dim:
        raise BundleError(manifest.path, f"norm stats have {norm.dim} channels, the feature layout {layout.dim}")
    b, f = settings.variations, settings.frames
    rep = {k: np.repeat(getattr(code, k)[None], b, axis=0) for k in ("f_p", "mu", "sigma")}  # (B, C) each

    def denoise_at(x_t: np.ndarray, t: int, alpha: np.ndarray) -> np.ndarray:
        n = x_t.shape[0] // b                       # 2 with guidance: the code repeats
        s = np.full((x_t.shape[0],), float(t), np.float32)
        code_rows = {k: np.concatenate([v] * n) for k, v in rep.items()}
        return denoiser.run(x_s=x_t, s=s, alpha=alpha, **code_rows)["x0"]

    denoise = dif.guided_denoiser(denoise_at, settings.alpha, settings.guidance)

    if loop:
        denoise = circular(denoise, f)
    rng = np.random.default_rng(settings.seed)
    if noise is None:
        noise = rng.standard_normal((b, f, layout.dim))  # what dif.sample would draw first
    noise = np.asarray(noise, np.float64)
    if noise.shape != (b, f, layout.dim) or not np.all(np.isfinite(noise)):
        raise StylizeError(f"initial noise must be finite ({b}, {f}, {layout.dim}) (variations, frames, features), "
                           f"got {noise.shape}")
    if on_noise is not None:
        on_noise(noise)
    x = dif.sample(denoise, schedule, (b, f, layout.dim), sampler=settings.sampler, steps=settings.steps,
                   eta=settings.eta, rng=rng, noise=noise, prediction=dif.Prediction(manifest.prediction),
                   progress=progress, init=init, strength=strength)
    feats = norm.denormalize(x)  # (B, F, N·6+3+3·K), K = len(layout.translated)
    if loop:
        feats = close_loop(feats)  # (B, F + 1, ...)
    rest_pos, _ = skeleton.rest_global()
    start_xz = (float(rest_pos[0, 0]), float(rest_pos[0, 2]))  # world x, z of joint 0 at rest
    names = list(names) if names is not None else [f"motion_{i}" for i in range(b)]
    return [features_to_motion(feats[i], skeleton, float(manifest.fps), float(manifest.length_unit),
                               start_xz=start_xz, root_motion=not settings.in_place, name=names[i], layout=layout)
            for i in range(b)]


def stylize(character_path: str | os.PathLike, bundle_dir: str | os.PathLike | None, prompt: Prompt, *,
            frames: int | None = None, seconds: float | None = None, variations: int = 1, seed: int = 0,
            alpha: float | None = None, steps: int | None = None, sampler: str | dif.Sampler | None = None, eta: float | None = None,
            guidance: float | None = None, in_place: bool = False, encoders_dir: str | os.PathLike | None = None,
            progress: Callable[[int, int], None] | None = None,
            optimization: Optimization = Optimization.ALL, noise: np.ndarray | None = None,
            on_noise: Callable[[np.ndarray], None] | None = None,
            expect_bundle_sha256: str | None = None, plant_feet: bool = True,
            root_motion: str = "keep", loop: bool = False,
            on_style: Callable[[StyleCode], None] | None = None, engine: str = "auto", clip: str | None = None,
            on_engine: Callable[[EngineChoice], None] | None = None, init: str = "noise",
            strength: float | None = None, motion_traits: str = "transfer") -> list[Motion]:
    """Stylize a character with a prompt (module docstring).

    ``init`` / ``strength``: how the diffusion engine's chains start (``stylizer.Stylizer.generate``:
    "noise", or "matching", a matching-engine variation of the bundle's training clip noised
    to ``strength``, default ``stylizer.INIT_STRENGTH``).

    Args:
        character_path: the ``.glb``/``.gltf`` character.
        bundle_dir: its bundle, or None to pick the default bundle that fits
            (:func:`find_bundle`).
        prompt: text, image, video or motion (:class:`Prompt`).
        frames: clip length (>= ``MIN_FRAMES``); None: ``seconds`` × the bundle's fps
            (rounded) if given, else 2 × the training clip.
        seconds: clip length in seconds (not with ``frames``).
        variations: clips to sample (one batch).
        seed: seeds the one ``numpy.random.Generator`` of the whole batch.
        alpha: content (0) to stylized (1) blend; steps, sampler, eta: the sampler
            (DESIGN §7); guidance: classifier-free guidance scale on the style (1 = none).
            None: the manifest's ``sampler_defaults`` (DDPM: every step).
        in_place: no horizontal root motion.
        encoders_dir: the prompt encoders (text / image / video prompts only).
        progress: ``progress(done, total)`` after every sampling step.
        optimization: ORT graph optimisation level.
        noise, on_noise: the initial noise x_T to start from (B, F, D), and a callback that
            receives the x_T used (:func:`sample_motions`), e.g. to compare another client.
        expect_bundle_sha256: refuse any bundle whose id (sha256 of its manifest.json,
            shown by ``motions-runtime info``) differs: for engines that pin a bundle.
        plant_feet: lock the feet in contact (``footplant.plant_feet``) where the
            character has feet; the ground is each clip's own floor.
        root_motion: ``keep`` (as sampled), ``in-place`` or ``bake`` (travel from the
            feet), ``footplant.RootMotion``; ``in_place=True`` means ``in-place``.
        loop: sample a loop made in the sampler (``looping``): the clip gets one more frame,
            a copy of its first, so that it plays seamlessly from its last key to its first.
        on_style: called once with the prompt's :class:`StyleCode` before sampling; its
            ``report`` says which styles the prompt reached and how well it matches the
            bank (``report.weak``), which the CLI prints.
        engine: ``auto`` (diffusion with ``bundle_dir`` or a fitting bundle, else
            matching), ``matching`` or ``diffusion`` (:data:`ENGINES`; module docstring).
            The matching engine takes no sampler settings (steps, sampler, eta, guidance,
            noise, loop, expect_bundle_sha256); ``alpha`` is its profile's intensity
            (default 1), its fps ``spec.CANONICAL_FPS``, its default length twice the clip.
        clip: the character's clip the matching engine varies (default
            ``matching.pick_clip``'s).
        on_engine: called once with the :class:`EngineChoice` before any clip is made.
        motion_traits: how the matching engine reads a motion prompt (``matching.MOTION_TRAITS``):
            "transfer" carries its own measured traits onto a biped character (with a bank
            that has a trait table), "nearest" takes the style its lookup reached.

    Returns:
        ``variations`` Motions on the character's skeleton at the bundle's fps (matching:
        ``CANONICAL_FPS``), named ``<default_name(prompt)>_<i>``.

    Raises:
        MotionsError subclasses, before any output exists: StylizeError (settings),
        NoBundleError (``diffusion``, or sampler settings given, and no bundle fits),
        FormatError (character / prompt file), BundleError (missing or tampered bundle,
        missing encoders), SkeletonError (skeleton mismatch), PromptError, GenMMError
        (the matching engine's clip).
    """
    if not isinstance(prompt, Prompt):
        raise StylizeError(f"prompt must be a Prompt, got {type(prompt).__name__}")
    character_path = Path(character_path)
    _int("variations", variations, 1)
    if frames is not None:
        _int("frames", frames, MIN_FRAMES)
        if frames > limits.MAX_OUTPUT_FRAMES:
            raise StylizeError(f"frames must be <= {limits.MAX_OUTPUT_FRAMES} (docs/reliability.md), got {frames}")
    if seconds is not None:
        if frames is not None:
            raise StylizeError("give frames or seconds, not both")
        if not (isinstance(seconds, (int, float)) and np.isfinite(seconds) and 0 < seconds <= limits.MAX_SECONDS):
            raise StylizeError(f"seconds must be a positive number up to {limits.MAX_SECONDS:g}, got {seconds!r}")
    if alpha is not None and not (np.isfinite(alpha) and 0.0 <= alpha <= 1.0):
        raise StylizeError(f"alpha must be in [0, 1] (0 = content branch, 1 = stylized), got {alpha:g}")
    mode = _root_mode(root_motion, in_place)
    if engine not in ENGINES:
        raise StylizeError(f"engine must be one of {list(ENGINES)}, got {engine!r}")
    character = _load_character(character_path)
    diffusion_only = {k: v for k, v in (("steps", steps), ("sampler", sampler), ("eta", eta), ("guidance", guidance),
                                        ("noise", noise), ("on_noise", on_noise), ("loop", loop or None),
                                        ("expect_bundle_sha256", expect_bundle_sha256)) if v is not None}
    if engine == "auto" and bundle_dir is None:
        try:
            find_bundle(character.skeleton, os.fspath(character_path), animation=_default_animation(character))
        except NoBundleError as e:
            if diffusion_only:  # settings of the sampler: the user meant a trained model
                raise NoBundleError(f"{e} (the settings {sorted(diffusion_only)} are the diffusion engine's)") from None
            engine = "fallback"
    if engine in ("matching", "fallback"):
        if diffusion_only:
            raise StylizeError(f"the matching engine takes no {sorted(diffusion_only)} (they are the diffusion "
                               f"engine's settings)")
        return _stylize_matching(character, character_path, prompt, frames=frames, seconds=seconds,
                                 variations=variations, seed=seed, alpha=alpha, in_place=in_place,
                                 encoders_dir=encoders_dir, optimization=optimization, plant_feet=plant_feet,
                                 mode=mode, clip=clip, on_style=on_style, on_engine=on_engine,
                                 fallback=engine == "fallback", bank_dir=bundle_dir, motion_traits=motion_traits)
    if clip is not None:
        raise StylizeError("a clip is chosen by the matching engine only (a bundle was trained on its own)")
    manifest = _resolve_bundle(character, character_path, bundle_dir, expect_bundle_sha256)
    if on_engine is not None:
        on_engine(EngineChoice("diffusion", manifest.path,
                               train_commands(character_path, manifest.character.get("animation"))))
    from motions_runtime.stylizer import Stylizer  # the warm API: the one diffusion path

    from motions_runtime.stylizer import INIT_STRENGTH

    st = Stylizer.from_manifest(manifest, skeleton=character.skeleton, encoders_dir=encoders_dir,
                                optimization=optimization, lazy=True)
    example = None
    if init == "matching":  # the bundle's training clip of this character, at the bundle's rate
        example = _bundle_clip(character, manifest, character_path)
    return st.generate(prompt, frames=frames, seconds=seconds, seed=seed, variations=variations, alpha=alpha,
                       steps=steps, sampler=sampler, eta=eta, guidance=guidance, plant_feet=plant_feet,
                       root_motion=mode, loop=loop, noise=noise, on_noise=on_noise, progress=progress,
                       on_style=on_style, init=init, strength=INIT_STRENGTH if strength is None else strength,
                       example=example)


def _bundle_clip(character, manifest: Manifest, character_path) -> Motion:
    """The bundle's training clip (``character.animation``, a ``NAME[START:STOP]`` range
    allowed) of the character, at the bundle's fps; ``StylizeError`` when the file lacks it."""
    from motions_runtime.formats import load_motion

    anim = manifest.character.get("animation")
    try:
        return load_motion(character_path, anim).resample(float(manifest.fps))
    except MotionsError as e:
        raise StylizeError(f"{character_path}: --init matching needs the bundle's training clip {anim!r}: {e}") from None


def _stylize_matching(character, character_path: Path, prompt: Prompt, *, frames: int | None, seconds: float | None,
                      variations: int, seed: int, alpha: float | None, in_place: bool,
                      encoders_dir: str | os.PathLike | None, optimization: Optimization, plant_feet: bool,
                      mode: RootMotion, clip: str | None, on_style: Callable[[StyleCode], None] | None,
                      on_engine: Callable[[EngineChoice], None] | None, fallback: bool,
                      bank_dir: str | os.PathLike | None = None, motion_traits: str = "transfer") -> list[Motion]:
    """The matching engine's path of :func:`stylize` (``motions_runtime.matching``); its
    styles come from ``bank_dir``'s bank and fitted profiles (``--engine matching --bundle``),
    else from the permissive bank (``matching.style_bank_bundle``)."""
    from motions_runtime import matching
    from motions_runtime.spec import CANONICAL_FPS

    example = matching.pick_clip(character.animations, clip, character_path)
    seed = _int("seed", seed, 0)
    fps = CANONICAL_FPS
    if seconds is not None:
        frames = int(round(float(seconds) * fps))
        if frames < MIN_FRAMES:
            raise StylizeError(f"{seconds:g} s is {frames} frames at {fps:g} fps; at least {MIN_FRAMES} frames are needed")
    if frames is None:  # twice the clip, as a bundle's default is twice its training clip
        frames = min(max(MIN_FRAMES, 2 * example.resample(fps).num_frames), limits.MAX_OUTPUT_FRAMES)
    frames = _int("frames", frames, MIN_FRAMES)
    if frames > limits.MAX_OUTPUT_FRAMES:
        raise StylizeError(f"frames must be <= {limits.MAX_OUTPUT_FRAMES} (docs/reliability.md), got {frames}")
    if variations * frames > 4 * limits.MAX_OUTPUT_FRAMES:
        raise StylizeError(f"{variations} variations x {frames} frames is over the limit of "
                           f"{4 * limits.MAX_OUTPUT_FRAMES} frames in one batch (docs/reliability.md)")
    # --engine matching --bundle B: B's bank (and its fitted profiles); else the permissive bank
    style = matching.prompt_style(prompt, encoders_dir, optimization=optimization,
                                  bank_dir=bank_dir, example=example, motion_traits=motion_traits)
    if on_engine is not None:
        t = style.transfer
        detail = None if t is None else f"{t.describe()} against the normal {t.content} takes"
        on_engine(EngineChoice("matching", style.bank, train_commands(character_path, example.name),
                               clip=example.name, style=style.style, fallback=fallback, detail=detail))
    if on_style is not None:
        on_style(style.code)
    base = default_name(prompt)
    intensity = dif.DEFAULT_ALPHA if alpha is None else float(alpha)
    log.info("matching engine: %d x %d frames of %r in %r at %g (seed %d)", variations, frames, example.name,
             style.style, intensity, seed)
    motions = matching.matching_motions(example, style.style, frames=frames, variations=variations, seed=seed,
                                        intensity=intensity, names=[f"{base}_{i}" for i in range(variations)], fps=fps,
                                        profile=style.profile)
    return _finish(motions, plant_feet, mode)


def _root_mode(root_motion, in_place: bool) -> RootMotion:
    try:
        mode = RootMotion(root_motion)
    except ValueError:
        raise StylizeError(f"root_motion must be one of {[m.value for m in RootMotion]}, got {root_motion!r}") from None
    return RootMotion.IN_PLACE if in_place else mode


def _finish(motions: list[Motion], plant: bool, mode: RootMotion, loop: bool = False) -> list[Motion]:
    """Planted feet and the root-motion mode (``footplant.finish_clip``): contacts on each
    clip's own floor, the rule the evaluation's foot-skating figure uses."""
    return [finish_clip(m, plant=plant, root_motion=mode, loop=loop) for m in motions]


def write_outputs(character_path: str | os.PathLike, motions: Sequence[Motion], out_path: str | os.PathLike, *,
                  name: str | None = None, bvh_path: str | os.PathLike | None = None,
                  fps: float | None = None) -> list[Path]:
    """Write a copy of the character with one new animation per motion (a glTF character;
    a skeleton GLB of a BVH, DeepMimic or egg character), or BVH files for ``out_path``
    ``.bvh`` (``formats.character.write_character_outputs``), and BVH files of
    ``bvh_path``.

    Animation names are ``<name>_<i>`` (default: each motion's own name); BVH files as
    :func:`output_paths`; ``fps``: the written frame rate (default
    ``formats.character.output_fps``: the input's, or the model's in a glTF copy).
    Everything is written atomically; when a later file fails, the files this call already
    wrote are removed again.

    Returns:
        the written paths, ``out_path``'s first.
    """
    from motions_runtime.formats.bvh import write_bvh
    from motions_runtime.formats.character import output_files, output_fps, write_character_outputs

    motions = list(motions)
    if not motions:
        raise StylizeError("no motions to write")
    if name is not None and not str(name).strip():
        raise StylizeError("the animation name is empty")
    out, bvhs = output_paths(character_path, out_path, bvh_path, len(motions))
    names = [f"{name}_{i}" for i in range(len(motions))] if name is not None else [m.name for m in motions]
    for n in names:
        _check_name(n)
    character = _load_character(Path(character_path))
    try:
        rate = output_fps(character, out, fps)
    except FormatError as e:
        raise StylizeError(str(e)) from None
    files = [*output_files(out, len(motions)), *bvhs]
    written: list[Path] = []
    before = {p: _identity(p) for p in files}
    try:
        written.extend(write_character_outputs(character, motions, out, names, fps=fps))
        for p, m, n in zip(bvhs, motions, names):
            write_bvh(p, (m if rate is None else m.resample(rate)).replace(name=n))
            written.append(p)
    except BaseException:
        # what this call wrote, and the file it was writing when a signal's exception came
        # right after the rename (a file other than the one that was there before)
        for p in files:
            if p in written or _identity(p) != before[p]:
                try:
                    p.unlink()
                except OSError:
                    pass
        raise
    return written


def _identity(path: Path) -> tuple[int, int] | None:
    """(device, inode) of ``path`` itself (not what a link names), None if absent."""
    try:
        st = os.lstat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


# --------------------------------------------------------------------------- info
def bundle_info(bundle_dir: str | os.PathLike) -> dict:
    """What ``motions-runtime info`` shows: a JSON-like summary of a bundle, and whether
    its files verify (``integrity``: "ok" or the error message).

    Keys: path, name, created_by, format_version, character, skeleton {joints, roots,
    names, parents_of_roots}, fps, length_unit, feature_dim, schedule, prediction,
    sampler_defaults, style_bank {file, k, temperature, entries, styles}, graphs {name:
    {file, bytes, inputs, outputs}}, files {rel: bytes}, total_bytes, parity, encoders,
    integrity.
    """
    m = load_bundle_manifest(bundle_dir)
    try:
        verify_bundle(bundle_dir)
        integrity = "ok"
    except BundleError as e:
        integrity = str(e)
    sk = m.build_skeleton()
    def size(rel: str) -> int | None:  # never stats a path outside the bundle (a symlink out)
        p = m.path / rel
        return p.stat().st_size if limits.path_inside(m.path, rel) and p.is_file() else None

    sizes = {rel: size(rel) for rel in m.files}
    sizes["manifest.json"] = (m.path / "manifest.json").stat().st_size
    styles: list[str] = []
    entries = None
    bank_path = m.path / m.style_bank["file"]
    if sizes.get(m.style_bank["file"]) is not None:
        try:
            s = [str(x) for x in read_bank_arrays(bank_path)["styles"]]  # headers checked first
            entries, styles = len(s), sorted(set(s))
        except MotionsError:
            pass
    return {
        "path": str(m.path), "id": m.sha256, "name": m.name, "created_by": m.created_by, "format_version": m.format_version,
        "character": dict(m.character),
        "skeleton": {"joints": sk.num_joints, "roots": [sk.names[r] for r in sk.roots], "names": list(sk.names)},
        "fps": float(m.fps), "length_unit": float(m.length_unit), "feature_dim": FeatureLayout.from_dict(m.feature_layout).dim,
        "schedule": dict(m.schedule), "prediction": m.prediction, "sampler_defaults": m.sampler_defaults.to_dict(),
        "style_bank": {**m.style_bank, "entries": entries, "styles": styles},
        "graphs": {g: {"file": s["file"], "bytes": sizes.get(s["file"]), "inputs": s["inputs"], "outputs": s["outputs"],
                       "opset": s["opset"], "ir_version": s["ir_version"]} for g, s in m.graphs.items()},
        "files": sizes, "total_bytes": sum(v for v in sizes.values() if v),
        "parity": m.parity, "encoders": dict(m.encoders), "integrity": integrity,
    }
