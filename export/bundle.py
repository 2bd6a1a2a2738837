"""Export a trained character run as a runtime bundle (DESIGN §8; the manifest's keys are
``motions_runtime.bundle.BUNDLE_KEYS``, the character's part of them the run's
``motions_runtime.spec.CharacterSpec``).

    run dir (config.json, model.safetensors, prompts.npz) + the style model it names
      ├─► style_encoder.onnx      motion (B, F, 147) → f_p, mu, sigma (B, C), proj (B, 384)
      ├─► canonical_decoder.onnx  f_p, f_m (B, F, C), mu, sigma → canonical (B, F, 147)
      ├─► denoiser.onnx           x_s, s, f_p, mu, sigma, alpha → x0 (B, F, N·6+3)
      ├─► style_bank.npz          the prompt bank (StyleBank.to_arrays)
      └─► manifest.json           every contract key, sha256 of every file, parity errors

Each graph is exported with the dynamo exporter (opset 18, weights embedded, dynamic
``batch`` and ``frames`` only), declared IR 8 and inlined (:func:`onnx_rules.prepare_model`),
refused if it breaks a rule (:func:`onnx_rules.check_model` raises ``UnsafeGraphError``),
and compared with torch at two other frame counts with ORT optimisation off and on, plus a
whole DDIM trajectory (:mod:`motions_export.parity`; ``ParityError``). The bundle is
written into a temporary directory beside the destination, verified with the runtime's
own reader (:func:`motions_runtime.bundle.verify_bundle`) and renamed into place, so a
failure never leaves a half-written bundle.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import onnx
import torch
from torch import nn

from motions_export import onnx_rules as R
from motions_export import parity as P
from motions_runtime import bundle as B
from motions_runtime.diffusion import SamplerDefaults
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.style_bank import LOOKUP_K, LOOKUP_TEMPERATURE

log = logging.getLogger(__name__)

OPSET = 18
IR_VERSION = 8
MAX_BATCH = 1024
MAX_FRAMES = 4096
#: frames of the example inputs the graphs are traced with; parity runs at other lengths
EXPORT_FRAMES = 64
PARITY_FRAMES = (37, 96)
PARITY_BATCH = 2
TRAJECTORY_STEPS = 20
DYNAMIC_DIMS = frozenset({"batch", "frames"})
#: what a new bundle's manifest names as its sampler (the runtime's one home of them)
SAMPLER_DEFAULTS = SamplerDefaults().to_dict()

Progress = Callable[[str], None]


def created_by() -> str:
    """``"motions-export <version>"``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("motions")
    except PackageNotFoundError:
        from motions_runtime import __version__ as v
    return f"motions-export {v}"


# --------------------------------------------------------------------------- graph wrappers
class StyleEncoderGraph(nn.Module):
    """E for export: motion (B, F, 147) normalised canonical features → (f_p, mu, sigma,
    proj); proj = E.project_text(f_p) (B, 384), the text-aligned vector (paper Eq. 5)."""

    def __init__(self, encoder: nn.Module):
        super().__init__()
        self.encoder = encoder

    def forward(self, motion: torch.Tensor):
        f_p, _f_m, mu, sigma = self.encoder(motion)
        return f_p, mu, sigma, self.encoder.project_text(f_p)


class CanonicalDecoderGraph(nn.Module):
    """D + AdaIN + head for export: (f_p (B, C), f_m (B, F, C), mu, sigma (B, C)) →
    canonical (B, F, 147) = head(AdaIN(D(f_p, f_m); mu, sigma)) (paper Eq. 3, Fig. 3)."""

    def __init__(self, decoder: nn.Module):
        super().__init__()
        self.decoder = decoder

    def forward(self, f_p: torch.Tensor, f_m: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor):
        from motions_training.nets import adain

        return self.decoder.head(adain(self.decoder(f_p, f_m), mu, sigma))


# --------------------------------------------------------------------------- ONNX export
@dataclass(frozen=True)
class ExportedGraph:
    """A checked graph: the prepared ``model``, its :class:`onnx_rules.GraphReport` and the
    export wall time (s)."""

    model: onnx.ModelProto
    report: R.GraphReport
    seconds: float

    def manifest_entry(self, file: str) -> dict:
        return {"file": file, "inputs": [t.to_dict() for t in self.report.inputs],
                "outputs": [t.to_dict() for t in self.report.outputs],
                "opset": self.report.opset, "ir_version": self.report.ir_version,
                "ops": dict(sorted(self.report.op_histogram.items()))}


def export_graph(
    module: nn.Module,
    args: tuple[torch.Tensor, ...],
    input_names: Sequence[str],
    output_names: Sequence[str],
    dynamic_shapes: Mapping[str, Mapping[int, Any]],
    *,
    int_inputs: Sequence[str] = (),
    dynamic_dims: frozenset[str] | set[str] = DYNAMIC_DIMS,
    name: str = "graph",
) -> ExportedGraph:
    """``torch.onnx.export(dynamo=True, opset_version=18, external_data=False)`` →
    :func:`onnx_rules.prepare_model` (IR 8, functions inlined) → :func:`onnx_rules.check_model`.

    ``dynamic_shapes`` maps input names to {axis: ``torch.export.Dim``}.

    Raises:
        UnsafeGraphError: the graph breaks a rule of DESIGN §8 (propagated as is).
        MotionsError: torch could not export the module.
    """
    module.eval()
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # torch.export's FutureWarnings
            prog = torch.onnx.export(module, args, dynamo=True, opset_version=OPSET, external_data=False,
                                     input_names=list(input_names), output_names=list(output_names),
                                     dynamic_shapes=dict(dynamic_shapes), verbose=False, report=False)
    except (RuntimeError, ValueError, TypeError, torch.onnx.OnnxExporterError) as e:
        if isinstance(e, MotionsError):
            raise
        raise MotionsError(f"{name}: torch.onnx.export failed: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from e
    model = R.prepare_model(prog.model_proto, IR_VERSION)
    model.producer_name = "motions-export"
    report = R.check_model(model, int_inputs=int_inputs, dynamic_dims=dynamic_dims, ir_version=IR_VERSION,
                           max_opset=OPSET)
    got_in = [t.name for t in report.inputs]
    got_out = [t.name for t in report.outputs]
    if got_in != list(input_names) or got_out != list(output_names):
        raise MotionsError(f"{name}: exported graph has inputs {got_in} / outputs {got_out}, expected "
                           f"{list(input_names)} / {list(output_names)}")
    seconds = time.perf_counter() - t0
    log.info("%s: exported in %.1f s, %d nodes, %d parameters", name, seconds, report.num_nodes,
             report.num_parameters)
    return ExportedGraph(model, report, seconds)


def _dims() -> tuple[Any, Any]:
    return (torch.export.Dim("batch", min=1, max=MAX_BATCH), torch.export.Dim("frames", min=2, max=MAX_FRAMES))


# --------------------------------------------------------------------------- atomic dirs
def _tmp_dir_beside(out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's 0700 is not what a published directory should have
    return tmp


def publish_dir(tmp: Path, out: Path, *, force: bool) -> None:
    """Rename the finished directory ``tmp`` to ``out``. An existing ``out`` is replaced
    only with ``force`` (moved aside, then deleted after the rename)."""
    old = None
    if out.exists() or out.is_symlink():
        if not force:
            raise FormatError(out, "already exists; pass --force to replace it")
        if not out.is_dir():
            raise FormatError(out, "exists and is not a directory")
        old = out.with_name(f".{out.name}.old-{os.getpid()}-{time.time_ns()}")
        os.replace(out, old)
    try:
        os.replace(tmp, out)
    except OSError:
        if old is not None:
            os.replace(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_json(path: Path, obj: Any) -> None:
    """Strict JSON (no NaN / inf), UTF-8, trailing newline."""
    try:
        text = json.dumps(obj, indent=1, allow_nan=False, ensure_ascii=False)
    except ValueError as e:
        raise FormatError(path, f"manifest holds a non-finite number: {e}") from None
    path.write_text(text + "\n", encoding="utf-8")


def save_onnx(model: onnx.ModelProto, path: Path) -> None:
    path.write_bytes(model.SerializeToString())


# --------------------------------------------------------------------------- encoders dir
def resolve_encoders(encoders: str | os.PathLike | None) -> B.EncodersManifest:
    """The verified encoders directory (``encoders``, else the first of
    :func:`motions_runtime.bundle.default_encoders_dirs` that holds a manifest).

    Raises:
        BundleError: none found (the shipped encoders are missing), or it
            fails verification.
    """
    hint = "the encoders ship with the package (encoders/ in a checkout); pass --encoders DIR or set $MOTIONS_ENCODERS"
    if encoders is not None:
        d = Path(encoders)
        if not (d / B.MANIFEST_NAME).is_file():
            raise B.BundleError(d, f"not an encoders directory (no manifest.json); {hint}")
        return B.load_encoders_manifest(d)
    for d in B.default_encoders_dirs():
        if (d / B.MANIFEST_NAME).is_file():
            return B.load_encoders_manifest(d)
    searched = ", ".join(str(d) for d in B.default_encoders_dirs())
    raise B.BundleError(None, f"no encoders directory found (searched {searched}); {hint}")


# --------------------------------------------------------------------------- the bundle
@dataclass(frozen=True)
class CharacterRun:
    """What a character run directory holds, loaded (torch objects in eval mode)."""

    run: Path
    info: dict                # config.json
    style_model: nn.Module    # StyleModel
    style_norm: Any           # NormStats of the style model's canonical features
    model: nn.Module          # TSDModel (EMA weights)
    checkpoint: Any           # train_character.CharacterCheckpoint (its .spec: the CharacterSpec)
    bank: Any                 # StyleBank


def _style_model_path(run: Path, info: dict) -> Path:
    p = Path(info["style_model"])
    from motions_runtime.paths import checkout_root

    root = checkout_root()
    for cand in (p, run / p, Path.cwd() / p) + ((root / p,) if root is not None else ()):
        if cand.is_file():
            return cand
    raise FormatError(run / "config.json", f"style_model {str(p)!r} not found (as given, nor relative to the run)")


def load_run(run: str | os.PathLike) -> CharacterRun:
    """Load a character run directory (config.json, model.safetensors, prompts.npz)."""
    from motions_training.style_model import load_checkpoint, style_norm
    from motions_training.train_character import PromptSet, load_character_model

    run = Path(run)
    for f in ("config.json", "model.safetensors", "prompts.npz"):
        if not (run / f).is_file():
            raise FormatError(run / f, "missing: not a trained character run (train with `motions-train character`)")
    try:
        info = json.loads((run / "config.json").read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise FormatError(run / "config.json", f"not valid JSON: {e}") from None
    for k in ("source", "style_model"):
        if k not in info:
            raise FormatError(run / "config.json", f"lacks key {k!r}")
    sm, sextra = load_checkpoint(_style_model_path(run, info))
    snorm = style_norm(sextra, info["style_model"])
    model, ck = load_character_model(run / "model.safetensors", sm)
    model.eval()
    bank = PromptSet.load(run / "prompts.npz").bank
    return CharacterRun(run, info, sm, snorm, model, ck, bank)


#: The license of a bundle whose models saw no non-commercial data (the code's own).
PERMISSIVE_LICENSE = "MIT"
#: The license of a bundle trained on, or with targets fitted to,
#: Bandai-Namco-Research-Motiondataset-2 (data/LICENSES.md).
NONCOMMERCIAL_LICENSE = "CC BY-NC 4.0 (non-commercial: trained on Bandai-Namco-Research-Motiondataset-2)"


def bundle_license(bank_styles: Iterable[str], style_model_styles: Iterable[str]) -> str:
    """The license a bundle carries: non-commercial when its bank or its stage-1 model
    holds a real style (``style_library.REAL_STYLES``: learned from Bandai-Namco mocap),
    else :data:`PERMISSIVE_LICENSE`. Decided from what the models were trained on, so a
    non-commercial model is never exported as permissive by a missing flag."""
    from motions_training.style_library import REAL_STYLES

    seen = set(bank_styles) | set(style_model_styles)
    return NONCOMMERCIAL_LICENSE if seen & set(REAL_STYLES) - {"normal"} else PERMISSIVE_LICENSE


def _style_model_styles(run: Path, info: dict) -> list[str]:
    """The styles of the stage-1 run beside the model (its config.json), or []."""
    cfg = _style_model_path(run, info).parent / "config.json"
    try:
        return list(json.loads(cfg.read_text(encoding="utf-8")).get("styles") or [])
    except (OSError, json.JSONDecodeError):
        return []


def _default_name(info: dict) -> str:
    src = info["source"]
    stem = Path(src["file"]).stem
    parts = [stem] + ([src["animation"]] if src.get("animation") else [])
    return re.sub(r"[^a-z0-9]+", "-", "-".join(parts).lower()).strip("-") or "character"


def _export_graphs(sm, model, say: Progress) -> tuple[dict[str, nn.Module], dict]:
    """Export the style encoder, the canonical decoder and the character's denoiser
    (``export_graph``: traced at batch ``PARITY_BATCH``, ``EXPORT_FRAMES`` frames, with
    dynamic batch and frames). Returns the torch modules and the exported graphs by name."""
    from motions_training.tsd_model import DENOISER_INPUTS, DENOISER_OUTPUTS, DenoiseGraph

    in_dim, char_dim = sm.config.encoder.in_dim, model.config.char_dim
    batch, frames = _dims()
    g = torch.Generator().manual_seed(0)
    bx, fx = PARITY_BATCH, EXPORT_FRAMES
    say("exporting style_encoder.onnx")
    enc_graph = StyleEncoderGraph(sm.encoder).eval()
    ex_enc = export_graph(enc_graph, (torch.randn(bx, fx, in_dim, generator=g),), ["motion"],
                          ["f_p", "mu", "sigma", "proj"], {"motion": {0: batch, 1: frames}}, name="style_encoder")
    say("exporting canonical_decoder.onnx")
    dec_graph = CanonicalDecoderGraph(sm.decoder).eval()
    with torch.no_grad():
        f_p0, f_m0, mu0, sg0 = sm.encoder(torch.randn(bx, fx, in_dim, generator=g))
    ex_dec = export_graph(dec_graph, (f_p0, f_m0, mu0, sg0), ["f_p", "f_m", "mu", "sigma"], ["canonical"],
                          {"f_p": {0: batch}, "f_m": {0: batch, 1: frames}, "mu": {0: batch}, "sigma": {0: batch}},
                          name="canonical_decoder")
    say("exporting denoiser.onnx")
    den_graph = DenoiseGraph(model).eval()
    den_args = (torch.randn(bx, fx, char_dim, generator=g), torch.tensor([10.0, 900.0]), f_p0, mu0, sg0,
                torch.tensor([1.0, 0.5]))
    ex_den = export_graph(den_graph, den_args, list(DENOISER_INPUTS), list(DENOISER_OUTPUTS),
                          {"x_s": {0: batch, 1: frames}, "s": {0: batch}, "f_p": {0: batch}, "mu": {0: batch},
                           "sigma": {0: batch}, "alpha": {0: batch}}, name="denoiser")
    modules = {"style_encoder": enc_graph, "canonical_decoder": dec_graph, "denoiser": den_graph}
    return modules, {"style_encoder": ex_enc, "canonical_decoder": ex_dec, "denoiser": ex_den}


def _torch_call(module: nn.Module, in_names: Sequence[str], names: Sequence[str]):
    """``inputs (name → array) → outputs (name → array)`` of a torch module, for the checks."""
    def call(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        with torch.no_grad():
            res = module(*(torch.from_numpy(np.asarray(inputs[k])) for k in in_names))
        res = res if isinstance(res, tuple) else (res,)
        return {n: r.numpy() for n, r in zip(names, res)}
    return call


def _parity(sm, modules: dict[str, nn.Module], blobs: dict[str, bytes], bank, schedule, char_dim: int,
            parity_frames: Sequence[int], trajectory_steps: int, threads: int | None, say: Progress) -> dict:
    """torch against ONNX Runtime: each graph at ``parity_frames`` (random inputs, bank
    styles as the condition, seed 0), then a ``trajectory_steps`` DDIM trajectory of the
    denoiser with the same noise. Returns the manifest's ``parity`` section; raises
    ``ParityError`` beyond the tolerance."""
    from motions_training.tsd_model import DENOISER_INPUTS, DENOISER_OUTPUTS

    in_dim, bx = sm.config.encoder.in_dim, PARITY_BATCH
    enc_graph, dec_graph, den_graph = modules["style_encoder"], modules["canonical_decoder"], modules["denoiser"]
    rng = np.random.default_rng(0)
    pick = rng.choice(len(bank.styles), size=bx, replace=len(bank.styles) < bx)
    cond = {"f_p": bank.f_p[pick], "mu": bank.mu[pick], "sigma": bank.sigma[pick],
            "alpha": np.array([1.0, 0.5][:bx] + [1.0] * max(0, bx - 2), np.float32)}
    enc_cases, dec_cases, den_cases = {}, {}, {}
    for f in parity_frames:
        x = rng.standard_normal((bx, f, in_dim)).astype(np.float32)
        enc_cases[f"frames_{f}"] = {"motion": x}
        with torch.no_grad():
            fp_, fm_, mu_, sg_ = (t.numpy() for t in sm.encoder(torch.from_numpy(x)))
        dec_cases[f"frames_{f}"] = {"f_p": fp_, "f_m": fm_, "mu": mu_, "sigma": sg_}
        den_cases[f"frames_{f}"] = {"x_s": rng.standard_normal((bx, f, char_dim)).astype(np.float32),
                                    "s": np.array([10.0, 900.0][:bx] + [500.0] * max(0, bx - 2), np.float32), **cond}
    parity: dict = {}
    say(f"parity: style_encoder at frames {list(parity_frames)}")
    parity["style_encoder"] = P.check_graph("style_encoder", blobs["style_encoder"],
                                            _torch_call(enc_graph, ["motion"], ["f_p", "mu", "sigma", "proj"]),
                                            enc_cases, threads=threads)
    say("parity: canonical_decoder")
    parity["canonical_decoder"] = P.check_graph("canonical_decoder", blobs["canonical_decoder"],
                                                _torch_call(dec_graph, ["f_p", "f_m", "mu", "sigma"], ["canonical"]),
                                                dec_cases, threads=threads)
    say("parity: denoiser")
    parity["denoiser"] = P.check_graph("denoiser", blobs["denoiser"],
                                       _torch_call(den_graph, list(DENOISER_INPUTS), list(DENOISER_OUTPUTS)),
                                       den_cases, threads=threads)
    say(f"parity: {trajectory_steps}-step DDIM trajectory")
    cond_t = {k: torch.from_numpy(np.asarray(v, np.float32)) for k, v in cond.items()}

    def torch_denoise(x: np.ndarray, s: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return den_graph(torch.from_numpy(x), torch.from_numpy(s), cond_t["f_p"], cond_t["mu"],
                             cond_t["sigma"], cond_t["alpha"]).numpy()

    parity["ddim_trajectory"] = P.trajectory_parity(torch_denoise, blobs["denoiser"], cond, schedule,
                                                    (bx, max(parity_frames), char_dim), steps=trajectory_steps,
                                                    seed=0, threads=threads)
    return parity


def export_bundle(
    run: str | os.PathLike,
    out: str | os.PathLike,
    *,
    encoders: str | os.PathLike | None = None,
    name: str | None = None,
    force: bool = False,
    parity_frames: Sequence[int] = PARITY_FRAMES,
    trajectory_steps: int = TRAJECTORY_STEPS,
    threads: int | None = None,
    progress: Progress | None = None,
) -> B.Manifest:
    """Export the character run ``run`` as a bundle directory ``out`` (see module docstring).

    Args:
        run: a ``motions-train character`` run directory.
        out: the bundle directory to create (must not exist unless ``force``).
        encoders: the encoders directory the bundle names by sha256 (default: searched
            as :func:`motions_runtime.bundle.default_encoders_dirs`); it must exist.
        name: the bundle's name (default: ``<source stem>-<animation>``, lowercase).
        force: replace an existing ``out``.
        parity_frames: frame counts of the torch-vs-ORT comparison (batch 2).
        trajectory_steps: DDIM steps of the trajectory check.
        threads: ORT intra-op threads for the checks (None: ORT's default).
        progress: called with a short message before each stage.

    Returns:
        the written bundle's :class:`motions_runtime.bundle.Manifest` (verified).

    Raises:
        BundleError: no encoders directory, or it is corrupt.
        FormatError: the run is incomplete, or ``out`` exists.
        UnsafeGraphError: a graph breaks the ONNX rules.
        ParityError: ORT and torch disagree beyond the tolerance.
    """
    say = progress or (lambda msg: None)
    run, out = Path(run), Path(out)
    if (out.exists() or out.is_symlink()) and not force:
        raise FormatError(out, "already exists; pass --force to replace it")
    enc = resolve_encoders(encoders)
    say(f"loading run {run}")
    cr = load_run(run)
    sm, model, spec = cr.style_model, cr.model, cr.checkpoint.spec
    c = sm.config.encoder.dim
    char_dim = model.config.char_dim
    text_dim = int(sm.config.encoder.text_dim)
    if cr.bank.proj.shape[1] != text_dim or cr.bank.f_p.shape[1] != c:
        raise FormatError(run / "prompts.npz", f"style bank is (proj {cr.bank.proj.shape}, f_p {cr.bank.f_p.shape}); "
                                               f"the style model needs ({text_dim}, {c})")
    if char_dim != spec.dim:
        raise FormatError(run / "model.safetensors", f"the TSD config has {char_dim} channels, its spec {spec.dim}")
    schedule = spec.schedule
    modules, graphs = _export_graphs(sm, model, say)
    blobs = {k: v.model.SerializeToString() for k, v in graphs.items()}
    parity = _parity(sm, modules, blobs, cr.bank, schedule, char_dim, parity_frames, trajectory_steps, threads, say)
    bank = cr.bank

    # ---- the bank's phrase vectors from the very text graph the runtime runs
    from motions_export.rebank import PROFILES_FILE, bank_with_labels, bank_with_traits, bundle_profiles_text, save_bank
    from motions_runtime.prompt_encoding import TextEncoder

    say(f"style bank: phrase vectors from {enc.text_encoder}")
    bank, phrases = bank_with_labels(bank, TextEncoder.from_encoders(enc, text_dim, threads=threads))
    license = bundle_license(bank.styles, _style_model_styles(cr.run, cr.info))
    bank = bank_with_traits(bank, license)
    if bank.traits is not None:
        say(f"style bank: the real styles' trait table ({len(bank.traits.styles)} entries) for motion prompts")

    # ---- write everything into a temp dir, verify, rename
    say(f"writing {out}")
    tmp = _tmp_dir_beside(out)
    try:
        files: dict[str, str] = {}
        for gname, blob in blobs.items():
            (tmp / f"{gname}.onnx").write_bytes(blob)
        save_bank(bank, tmp / "style_bank.npz")
        profiles = bundle_profiles_text(bank, license)
        if profiles is not None:
            (tmp / PROFILES_FILE).write_text(profiles, encoding="utf-8")
        for f in sorted(p.name for p in tmp.iterdir()):
            files[f] = B.sha256_file(tmp / f)
        src = cr.info["source"]
        manifest = {
            "format_version": B.FORMAT_VERSION,
            "kind": B.BUNDLE_KIND,
            "name": name or _default_name(cr.info),
            "character": {"source_file": Path(src["file"]).name, "animation": src.get("animation"),
                          "source_frames": spec.source_frames,
                          "license": license},
            **spec.to_manifest(),   # skeleton, fps, length_unit, feature_layout, norm, schedule, prediction, body_parts
            "style_norm": cr.style_norm.to_dict(),
            "sampler_defaults": dict(SAMPLER_DEFAULTS),
            "style_bank": {"file": "style_bank.npz", "k": LOOKUP_K, "temperature": LOOKUP_TEMPERATURE,
                           "phrases": phrases, **({"profiles": PROFILES_FILE} if profiles is not None else {})},
            "graphs": {gname: ex.manifest_entry(f"{gname}.onnx") for gname, ex in graphs.items()},
            "configs": {"tsd": model.config.to_dict(), "style_model": sm.config.to_dict()},
            "encoders": {"sha256": enc.sha256, "text_dim": text_dim},
            "files": files,
            "parity": parity,
            "created_by": created_by(),
        }
        manifest = {k: manifest[k] for k in B.BUNDLE_KEYS}      # the contract's order
        write_json(tmp / B.MANIFEST_NAME, manifest)
        B.verify_bundle(tmp)  # the runtime's reader accepts what we wrote
        publish_dir(tmp, out, force=force)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    m = B.verify_bundle(out)
    log.info("wrote bundle %s (%s): graphs %s", out, m.name,
             {k: os.path.getsize(out / f"{k}.onnx") for k in graphs})
    return m

