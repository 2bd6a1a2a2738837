"""Style prompt → style code (f_p, μ, σ) at run time, numpy + onnxruntime (bundle contract).

This module runs the encoders (and owns the :class:`Prompt` type); the preprocessing it
calls (tokenizer, image and video loading, ConSE) is ``motions_runtime.prompts``, shared
with training.

Four kinds of prompt (:class:`Prompt`), two routes:

- **motion** (a BVH / glTF / DeepMimic / egg clip of a human): retarget to the canonical
  skeleton (``retarget.retarget_to_canonical``), resample to the bundle's ``fps``, take
  at most ``configs.style_model.encoder.max_len`` frames (the centre window: the longest
  window E was trained on), canonical features with length unit 1 (metres,
  ``features.motion_to_features``), normalise with the manifest's ``style_norm``, run
  ``style_encoder.onnx`` → (f_p, μ, σ) directly (paper Eq. 1).
- **text / image / video** → a 384-d vector z in the text space (DESIGN §5), then the
  bundle's style bank (``style_bank.StyleBank.lookup(z, k, temperature)`` with the
  manifest's ``style_bank.k`` and ``style_bank.temperature``) → (f_p, μ, σ):

  - text: ``prompts.Tokenizer`` (the encoders' ``tokenizer.json``) → ``input_ids``,
    ``attention_mask`` (int64 (1, L)) → ``text_encoder.onnx`` → ``text_embedding`` (1, 384);
  - image: ``prompts.load_image`` → ``prompts.image_to_input`` (1, 3, 224, 224) →
    ``image_encoder.onnx`` → ``class_probs`` (1, 1000) → ConSE
    (``prompts.conse(probs, class_text_emb, conse_k)``) → z;
  - video: five evenly spaced frames (``prompts.load_video_frames``), each as an image,
    the mean of their five ConSE vectors renormalised to unit length.

Every :class:`StyleCode` carries a ``report`` (``style_bank.LookupReport``): the styles the
lookup of z reached with their summed weights, and the match strength (the best bank score
of z), weak below ``style_bank.WEAK_MATCH``. For a motion prompt the report is the same
lookup of the style encoder's ``proj`` output (the clip in the text space), weak below
``style_bank.WEAK_MOTION_MATCH``; it explains the clip, its code is still E's own.

The encoders directory (shared by all bundles, shipped with the package) is found by its
id, which the bundle names (``encoders.sha256``): in ``encoders_dir`` if given, else in
``bundle.default_encoders_dirs()`` (``$MOTIONS_ENCODERS``, then the shipped encoders). It
is only needed for text, image and video prompts.
"""

from __future__ import annotations

import enum
import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from motions_runtime import prompts as P
from motions_runtime.bundle import (
    BundleError,
    EncodersManifest,
    Manifest,
    default_encoders_dirs,
    find_encoders,
    load_encoders_manifest,
)
from motions_runtime.errors import FormatError, MotionsError
from motions_runtime.onnx_session import Graph, Optimization, TensorSpec
from motions_runtime.motion import Motion
from motions_runtime.style_bank import TYPICAL_MOTION_MATCH, WEAK_MOTION_MATCH, LookupReport, StyleBank, load_bank

log = logging.getLogger(__name__)


class PromptKind(str, enum.Enum):
    TEXT = "text"
    IMAGE = "image"
    VIDEO = "video"
    MOTION = "motion"


@dataclass(frozen=True)
class Prompt:
    """A style prompt: ``kind`` (text | image | video | motion) and ``value`` (the text, or
    the path of the image / video / motion file). Validated on creation: an empty text
    or path raises ``prompts.PromptError``."""

    kind: PromptKind
    value: str

    def __post_init__(self) -> None:
        try:
            kind = PromptKind(self.kind)
        except ValueError:
            raise P.PromptError(None, f"prompt kind must be one of {[k.value for k in PromptKind]}, "
                                      f"got {self.kind!r}") from None
        object.__setattr__(self, "kind", kind)
        if not isinstance(self.value, (str, os.PathLike)):
            raise P.PromptError(None, f"{kind.value} prompt must be a string or a path, got {type(self.value).__name__}")
        value = os.fspath(self.value)
        if not value.strip():
            what = "text prompt is empty" if kind is PromptKind.TEXT else f"{kind.value} prompt names no file"
            raise P.PromptError(None, what)
        if kind is PromptKind.TEXT:
            from motions_runtime import limits

            bad = limits.text_problem(value, limits.MAX_PROMPT_CHARS)
            if bad:
                raise P.PromptError(None, f"text prompt {value[:40]!r} {bad}")
        object.__setattr__(self, "value", value)

    @classmethod
    def text(cls, text: str) -> "Prompt":
        return cls(PromptKind.TEXT, text)

    @classmethod
    def image(cls, path: str | os.PathLike) -> "Prompt":
        return cls(PromptKind.IMAGE, os.fspath(path))

    @classmethod
    def video(cls, path: str | os.PathLike) -> "Prompt":
        return cls(PromptKind.VIDEO, os.fspath(path))

    @classmethod
    def motion(cls, path: str | os.PathLike) -> "Prompt":
        return cls(PromptKind.MOTION, os.fspath(path))

    def describe(self) -> str:
        return f"{self.kind.value} {self.value!r}" if self.kind is PromptKind.TEXT else f"{self.kind.value} {self.value}"


@dataclass(frozen=True, eq=False)
class StyleCode:
    """What the denoiser is conditioned on: f_p (C,), μ (C,), σ (C,) float32, plus how it
    was found: ``z`` (384,) the text-space vector (None for a motion prompt),
    ``nearest`` the style bank's nearest styles with their cosine (empty for motion) and
    ``report`` what the prompt reached in the bank (:class:`style_bank.LookupReport`; for a
    motion prompt, the bank lookup of the clip's ``proj``, which informs but does not make
    the code; None for a bundle whose style encoder has no ``proj`` output)."""

    f_p: np.ndarray
    mu: np.ndarray
    sigma: np.ndarray
    z: np.ndarray | None = None
    nearest: tuple[tuple[str, float], ...] = field(default=())
    report: LookupReport | None = None
    traits: np.ndarray | None = None  # a motion prompt's measured traits (style_traits.TRAIT_NAMES), if any

    def __post_init__(self) -> None:
        for name in ("f_p", "mu", "sigma"):
            a = np.asarray(getattr(self, name), np.float32).reshape(-1)
            if not np.all(np.isfinite(a)):
                raise MotionsError(f"style code: {name} holds NaN or inf")
            object.__setattr__(self, name, a)
        if not (self.f_p.shape == self.mu.shape == self.sigma.shape):
            raise MotionsError(f"style code: f_p, mu, sigma differ in size: {self.f_p.shape} {self.mu.shape} {self.sigma.shape}")
        if np.any(self.sigma <= 0):
            raise MotionsError("style code: sigma must be positive")


class TextEncoder:
    """The encoders' text graph run by ONNX Runtime: texts → (N, 384) unit vectors.

    The one text-embedding path of the runtime: prompts at run time, and, at export, the
    style bank's phrase vectors and the ConSE class-name embeddings, so every 384-d vector
    a lookup compares comes from the very graph the runtime runs. ``tokenizer.json`` →
    ``input_ids``, ``attention_mask`` int64 (b, L) (batches of similar length, padded to
    the longest) → ``text_embedding`` (b, 384), mean-pooled and unit length in the graph.
    """

    def __init__(self, graph: str | os.PathLike, tokenizer: str | os.PathLike, inputs: tuple[str, str] | list[str],
                 output: str, dim: int, *, optimization: Optimization = Optimization.ALL,
                 threads: int | None = None, batch_size: int = 64):
        self.inputs = tuple(inputs)
        self.output = output
        self.dim = int(dim)
        self.batch_size = int(batch_size)
        self.tokenizer = P.Tokenizer.from_file(tokenizer)
        self.graph = Graph(graph, [TensorSpec(n, "int64", ("batch", None)) for n in self.inputs],
                           [TensorSpec(output, "float32", ("batch", self.dim))], optimization=optimization,
                           threads=threads)

    @classmethod
    def from_encoders(cls, enc: EncodersManifest, dim: int = 384, **kw) -> "TextEncoder":
        t = enc.text
        return cls(enc.text_encoder, enc.tokenizer, t["inputs"], t["output"], dim, **kw)

    def embed(self, texts: str | list[str] | tuple[str, ...]) -> np.ndarray:
        """Texts → float32 (N, dim) unit rows (PromptError for no text or a blank one)."""
        texts = [texts] if isinstance(texts, str) else list(texts)
        self.tokenizer.encode(texts)  # validates: empty list, non-string or blank text
        order = sorted(range(len(texts)), key=lambda i: len(texts[i]))
        out = np.empty((len(texts), self.dim), np.float32)
        for s in range(0, len(order), self.batch_size):
            idx = order[s:s + self.batch_size]
            ids, mask = self.tokenizer.encode([texts[i] for i in idx])  # (b, L) int64 each
            emb = self.graph.run(**{self.inputs[0]: ids, self.inputs[1]: mask})[self.output]
            n = np.linalg.norm(emb, axis=1, keepdims=True)
            if not (np.all(np.isfinite(n)) and np.all(n > 1e-8)):
                raise MotionsError(f"{self.graph.path}: text embedding is zero or not finite")
            out[idx] = emb / n
        return out


def _graph(manifest: Manifest, name: str, optimization: Optimization) -> Graph:
    return Graph.from_manifest_entry(manifest.path, manifest.graphs[name], optimization=optimization)


class PromptEncoder:
    """Turns :class:`Prompt`s into :class:`StyleCode`s for one (verified) bundle.

    Sessions and the encoders directory are opened on first use, so a motion prompt never
    needs the encoders and a text prompt never opens the image graph.
    """

    def __init__(self, manifest: Manifest, encoders_dir: str | os.PathLike | None = None, *,
                 optimization: Optimization = Optimization.ALL):
        self.manifest = manifest
        self.encoders_dir = None if encoders_dir is None else Path(encoders_dir)
        self.optimization = Optimization(optimization)
        self._bank: StyleBank | None = None
        self._style_encoder: Graph | None = None
        self._enc: EncodersManifest | None = None
        self._text: TextEncoder | None = None
        self._image: Graph | None = None
        self._class_emb: np.ndarray | None = None

    # ------------------------------------------------------------------ resources
    @property
    def bank(self) -> StyleBank:
        if self._bank is None:
            path = self.manifest.file(self.manifest.style_bank["file"])
            self._bank = load_bank(path)  # headers checked before any array is read
            text_dim = int(self.manifest.encoders["text_dim"])
            if self._bank.proj.shape[1] != text_dim:
                raise BundleError(path, f"style bank vectors have {self._bank.proj.shape[1]} dims, "
                                        f"the manifest's encoders.text_dim is {text_dim}")
        return self._bank

    @property
    def style_encoder(self) -> Graph:
        if self._style_encoder is None:
            self._style_encoder = _graph(self.manifest, "style_encoder", self.optimization)
        return self._style_encoder

    @property
    def encoders(self) -> EncodersManifest:
        """The verified encoders directory the bundle names (by its manifest's sha256)."""
        if self._enc is None:
            want = str(self.manifest.encoders["sha256"])
            hint = ("the encoders ship with the package; pass --encoders DIR (or set $MOTIONS_ENCODERS) only for "
                    "others, and point a bundle at them with `motions-export rebank BUNDLE --encoders DIR`")
            if self.encoders_dir is not None:
                if not (self.encoders_dir / "manifest.json").is_file():
                    raise BundleError(self.encoders_dir, f"encoders directory not found (no manifest.json); {hint}")
                enc = load_encoders_manifest(self.encoders_dir, verify=True)
                if enc.sha256 != want:
                    raise BundleError(self.encoders_dir / "manifest.json",
                                      f"these encoders (sha256 {enc.sha256[:12]}...) are not the ones the bundle "
                                      f"was exported with ({want[:12]}...); {hint}")
            else:
                enc = find_encoders(want, default_encoders_dirs())
            self._enc = enc
            log.debug("encoders: %s", enc.path)
        return self._enc

    def _enc_graph(self, section: dict, ins: list[TensorSpec], outs: list[TensorSpec]) -> Graph:
        return Graph(self.encoders.path / section["file"], ins, outs, optimization=self.optimization)

    @property
    def text_encoder(self) -> TextEncoder:
        if self._text is None:
            self._text = TextEncoder.from_encoders(self.encoders, int(self.manifest.encoders["text_dim"]),
                                                   optimization=self.optimization)
        return self._text

    @property
    def image_graph(self) -> Graph:
        if self._image is None:
            im = self.encoders.image
            n_cls = int(self.class_embeddings.shape[0])
            self._image = self._enc_graph(im, [TensorSpec(im["input"], "float32", ("batch", 3, P.IMAGE_SIZE, P.IMAGE_SIZE))],
                                          [TensorSpec(im["output"], "float32", ("batch", n_cls))])
        return self._image

    @property
    def tokenizer(self) -> P.Tokenizer:
        return self.text_encoder.tokenizer

    @property
    def class_embeddings(self) -> np.ndarray:
        if self._class_emb is None:
            path = self.encoders.class_text_emb
            try:
                e = np.load(path, allow_pickle=False)
            except (OSError, ValueError) as err:
                raise BundleError(path, f"cannot read the class text embeddings: {err}") from None
            dim = int(self.manifest.encoders["text_dim"])
            if e.ndim != 2 or e.shape[1] != dim or e.dtype.kind != "f":
                raise BundleError(path, f"class text embeddings must be float (classes, {dim}), got {e.dtype} {e.shape}")
            self._class_emb = e.astype(np.float32)
        return self._class_emb

    # ------------------------------------------------------------------ encoding
    def text_vector(self, text: str) -> np.ndarray:
        """z (384,) of a text: tokenizer → text_encoder.onnx (mean-pooled, unit length)."""
        return self.text_encoder.embed([text])[0]

    def _conse(self, images: np.ndarray, where: str) -> np.ndarray:
        """(N, 224, 224, 3) images → (N, 384) ConSE vectors."""
        x = P.image_to_input(images)  # (N, 3, 224, 224)
        im = self.encoders.image
        probs = self.image_graph.run(**{im["input"]: x})[im["output"]]  # (N, 1000)
        try:
            return P.conse(probs, self.class_embeddings, int(self.encoders.conse_k))
        except P.PromptError as e:
            raise P.PromptError(where, e.problem) from None

    def image_vector(self, path: str | os.PathLike) -> np.ndarray:
        """z (384,) of an image file by ConSE (module docstring)."""
        return self._conse(P.load_image(path)[None], os.fspath(path))[0]

    def video_vector(self, path: str | os.PathLike) -> np.ndarray:
        """z (384,): the mean of the ConSE vectors of five evenly spaced frames, renormalised."""
        frames = P.load_video_frames(path)  # (5, 224, 224, 3)
        z = self._conse(frames, os.fspath(path)).mean(axis=0)
        return _unit(z, f"{os.fspath(path)}: video feature")

    def motion_code(self, path: str | os.PathLike) -> StyleCode:
        """(f_p, μ, σ) of a human motion clip through ``style_encoder.onnx``; or, when the
        bank has a trait table and the clip's measured traits recognise a labelled style
        (:meth:`style_bank.TraitTable.report`), the bank's code of that style, looked up as
        a text prompt of it would be (``report.basis == "traits"``)."""
        from motions_runtime.features import motion_to_features
        from motions_runtime.style_traits import traits

        path = Path(path)
        try:
            max_len = int(self.manifest.configs["style_model"]["encoder"]["max_len"])
        except (KeyError, TypeError):
            raise BundleError(self.manifest.path / "manifest.json",
                              "configs.style_model.encoder.max_len is missing (needed for motion prompts)") from None
        canon = canonical_prompt_motion(path, float(self.manifest.fps), max_len)
        feats = motion_to_features(canon, 1.0)  # (F, 147): canonical features, metres
        x = self.manifest.build_style_norm().normalize(feats)[None]  # (1, F, 147)
        out = self.style_encoder.run(motion=x)
        report = None
        if "proj" in out:  # (1, 384): the clip in the text space, compared with the bank as text is
            report = self._report(out["proj"][0], weak_below=WEAK_MOTION_MATCH, typical=TYPICAL_MOTION_MATCH)
            log.info("%s: nearest bank styles %s (match %.2f%s)", path, report.describe(), report.match,
                     ", weak" if report.weak else "")
        table = self.bank.traits
        measured = None
        if table is not None:
            try:
                measured = traits(canon).vector()
                found = table.report(measured)
            except MotionsError as e:  # no legs / zero height: the encoder's code stands
                log.info("%s: no traits measured (%s)", path, e)
                found = None
            if found is not None:
                z = self.bank.style_vector(found.styles)
                sb = self.manifest.style_bank
                f_p, mu, sigma = self.bank.lookup(z, k=int(sb["k"]), temperature=float(sb["temperature"]))
                match = report.match if report is not None else float("nan")
                report = replace(found, match=match, weak_below=WEAK_MOTION_MATCH, typical=TYPICAL_MOTION_MATCH)
                log.info("%s: recognised by its traits as %s (%.2f SD from the nearest labelled takes)", path,
                         report.describe(), report.distance)
                return StyleCode(f_p, mu, sigma, z=z, report=report, traits=measured)
        return StyleCode(out["f_p"][0], out["mu"][0], out["sigma"][0], report=report, traits=measured)

    def _report(self, z: np.ndarray, **bounds: float) -> LookupReport:
        sb = self.manifest.style_bank
        return self.bank.report(z, k=int(sb["k"]), temperature=float(sb["temperature"]), **bounds)

    def encode(self, prompt: Prompt) -> StyleCode:
        """The style code of any prompt (module docstring)."""
        prompt = prompt if isinstance(prompt, Prompt) else Prompt(*prompt)
        if prompt.kind is PromptKind.MOTION:
            return self.motion_code(prompt.value)
        if prompt.kind is PromptKind.TEXT:
            z = self.text_vector(prompt.value)
        elif prompt.kind is PromptKind.IMAGE:
            z = self.image_vector(prompt.value)
        else:
            z = self.video_vector(prompt.value)
        sb = self.manifest.style_bank
        f_p, mu, sigma = self.bank.lookup(z, k=int(sb["k"]), temperature=float(sb["temperature"]))
        nearest = tuple(self.bank.nearest_styles(z, 3))
        log.info("%s: nearest styles %s", prompt.describe(), ", ".join(f"{n} ({c:.2f})" for n, c in nearest))
        report = self._report(z)
        log.info("%s: reached %s (match %.2f%s)", prompt.describe(), report.describe(), report.match,
                 ", weak" if report.weak else "")
        return StyleCode(f_p, mu, sigma, z=z, nearest=nearest, report=report)


def canonical_prompt_motion(path: str | os.PathLike, fps: float, max_len: int) -> Motion:
    """The canonical motion a motion prompt is read as: the file's clip, its centre
    ``max_len`` frames at ``fps`` (the style encoder's longest window), retargeted to the
    canonical skeleton (``retarget.retarget_to_canonical``), metres.

    Raises:
        FormatError: the file is missing, unreadable, or cannot be retargeted.
        ImplausibleMotionError: the clip is not a standing human (a quadruped, no up).
    """
    from motions_runtime.errors import ImplausibleMotionError
    from motions_runtime.formats import load_motion
    from motions_runtime.retarget import retarget_to_canonical

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "style motion file not found")
    clip = load_motion(path)
    # crop before resampling: a clip of huge duration (Frame Time 1000 s) is never resampled whole
    keep = int(np.ceil((max_len + 1) / fps * clip.fps)) + 1
    if clip.num_frames > keep:
        start = (clip.num_frames - keep) // 2
        log.info("%s: style motion of %d frames cropped to its centre %d (E's longest window, %d frames at "
                 "%g fps)", path, clip.num_frames, keep, max_len, fps)
        clip = clip.slice(start, start + keep)
    try:
        canon = retarget_to_canonical(clip, source=path).resample(fps)
    except ImplausibleMotionError:
        raise  # not a standing human (a quadruped, no up): names the file and what was measured
    except MotionsError as e:
        raise FormatError(path, f"cannot retarget the style motion to the canonical skeleton: {e}") from None
    if canon.num_frames > max_len:
        start = (canon.num_frames - max_len) // 2
        canon = canon.slice(start, start + max_len)
    return canon


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, np.float32).reshape(-1)
    n = float(np.linalg.norm(v))
    if not (np.isfinite(n) and n > 1e-8):
        raise MotionsError(f"{what} is zero or not finite")
    return v / n
