"""Torch-free preprocessing of style prompts (DESIGN §5), shared by training and runtime.

This module turns a prompt's *input* (text, an image file, a video file) into encoder
inputs and back (tokens, pixel arrays, ConSE); it runs no model. The runtime's step from a
prompt to a style code (f_p, μ, σ) through the bundle's ONNX encoders and style bank is
``motions_runtime.prompt_encoding``, which calls this module.

Glossary: a *prompt* is text, an image or a video; its *feature* lives in the 384-d
all-MiniLM-L6-v2 sentence space, our stand-in for CLIP's joint space.

- Text: :class:`Tokenizer` wraps a HuggingFace ``tokenizer.json`` (``tokenizers``
  package) and returns ``input_ids`` / ``attention_mask`` (int64) for the text encoder.
- Image: :func:`load_image` → (224, 224, 3) float32 RGB in [0, 1];
  :func:`image_to_input` → (N, 3, 224, 224) float32 scaled as EfficientNet-Lite wants,
  ``(x·255 − 127) / 128``.
- Video: :func:`load_video_frames` decodes a GIF / MP4 / ... (imageio; MP4 through
  imageio-ffmpeg) and returns ``n`` (default 5) evenly spaced frames, each prepared as an
  image (the paper averages the features of five frames); MP4-family containers need the
  ``[video]`` extra (imageio-ffmpeg), GIF/APNG/WebP only ``[prompts]``.
- :func:`conse`: ConSE (Norouzi et al., ICLR 2014) maps ImageNet class probabilities into
  the text space: the top-k probabilities weight the text embeddings of the class names.
- :func:`imagenet_class_names`: the 1000 ImageNet-1k class names, in index order.

Only numpy is imported at module load; Pillow, imageio and tokenizers are imported when a
function needs them, and a missing one raises :class:`PromptDependencyError`. Bad input
(unreadable file, empty text, wrong shape) raises :class:`PromptError`, naming the file.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import struct
import warnings
from collections.abc import Sequence
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

from .errors import FormatError

log = logging.getLogger(__name__)

IMAGE_SIZE = 224
#: Centre crop of the short side kept before resizing: 224 / (224 + 32), the TF
#: EfficientNet evaluation crop (``crop_padding=32``). Measured on sklearn's sample
#: images it gives more confident, correct classes than the full short side (1.0).
CROP_FRACTION = 0.875
N_VIDEO_FRAMES = 5
CONSE_K = 10
N_IMAGENET_CLASSES = 1000

PathLike = str | os.PathLike


class PromptError(FormatError):
    """A style prompt cannot be used: unreadable image/video, empty text, bad shape."""


class PromptDependencyError(PromptError):
    """A prompt feature needs an optional package that is not installed."""


def _require(module: str, package: str, feature: str, extra: str = "prompts") -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise PromptDependencyError(
            None, f"{feature} needs the package '{package}' (pip install 'motions[{extra}]'): {e}"
        ) from e


#: containers decoded by ffmpeg (the ``[video]`` extra: imageio-ffmpeg, ~165 MB installed)
FFMPEG_SUFFIXES = (".mp4", ".m4v", ".mov", ".avi", ".webm", ".mkv")


# --------------------------------------------------------------------------- text


class Tokenizer:
    """A HuggingFace fast tokenizer read from a ``tokenizer.json`` file.

    all-MiniLM-L6-v2's file truncates at 128 tokens and pads every text to 128. With
    ``pad_to_longest=True`` (default) a batch is padded only to its longest text instead,
    which gives the same mean-pooled embeddings (padding is masked out) at a fraction of
    the cost; ``False`` keeps the file's own padding length. The file's truncation is kept.

    Works with both tokenizers APIs: 0.x (``Tokenizer.encode_batch``, padding and
    truncation as dicts) and 1.x (encoding through ``Tokenizer.compile()``, padding and
    truncation as objects). Padding is always done here, in numpy, from the file's pad id,
    so no padding call of either API is used.
    """

    def __init__(self, tokenizer: Any, path: str | None = None, pad_to_longest: bool = True):
        self._tok = tokenizer
        self.path = path
        pad = tokenizer.padding
        self._pad_id = int(_setting(pad, "pad_id", 0)) if pad is not None else 0
        fixed = _setting(pad, "length", None) if pad is not None else None
        self._pad_length = None if (pad_to_longest or fixed is None) else int(fixed)
        # 1.x encodes through a compiled tokenizer; 0.x encodes on the tokenizer itself
        self._encoder = tokenizer.compile() if hasattr(tokenizer, "compile") else tokenizer

    @classmethod
    def from_file(cls, path: PathLike, pad_to_longest: bool = True) -> Tokenizer:
        tokenizers = _require("tokenizers", "tokenizers", "text tokenisation")
        path = os.fspath(path)
        try:
            tok = tokenizers.Tokenizer.from_file(path)
            return cls(tok, path, pad_to_longest)
        except Exception as e:  # the Rust binding raises a bare Exception on bad files
            raise PromptError(path, f"cannot read tokenizer: {e}") from e

    @property
    def max_length(self) -> int | None:
        """Truncation length of the file (tokens, including [CLS] and [SEP]), if any."""
        trunc = self._tok.truncation
        return None if trunc is None else int(_setting(trunc, "max_length", 0))

    def _encode_unpadded(self, texts: list[str]) -> tuple[list[list[int]], list[bool]]:
        """Token ids of each text, truncated as the file says, unpadded; and which overflowed."""
        if hasattr(self._tok, "compile"):  # tokenizers 1.x: no padding per call
            ids = [list(e.ids) for e in self._encoder.encode_batch(texts, padding=None)]
            limit = self.max_length
            long = [i for i, e in enumerate(ids) if limit is not None and len(e) >= limit]
            over = [False] * len(texts)
            if long:  # a text at the limit: did truncation cut it?
                full = self._encoder.encode_batch([texts[i] for i in long], padding=None, truncation=None)
                for i, e in zip(long, full):
                    over[i] = len(e.ids) > len(ids[i])
            return ids, over
        self._tok.no_padding()  # tokenizers 0.x: padding is a setting of the tokenizer
        encs = self._tok.encode_batch(texts)
        return [list(e.ids) for e in encs], [bool(e.overflowing) for e in encs]

    def encode(self, texts: str | Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """Tokenise texts → ``(input_ids, attention_mask)``, both int64 (N, L).

        Raises PromptError for no text, a non-string, or a blank text.
        """
        if isinstance(texts, str):
            texts = [texts]
        texts = list(texts)
        if not texts:
            raise PromptError(None, "no text prompt given (empty list)")
        for i, t in enumerate(texts):
            if not isinstance(t, str):
                raise PromptError(None, f"text prompt {i} is a {type(t).__name__}, not a string")
            if not t.strip():
                raise PromptError(None, f"text prompt {i} is empty")
        ids, over = self._encode_unpadded(texts)
        for t, e, o in zip(texts, ids, over):
            if o:
                log.warning("text prompt truncated to %d tokens: %.60r", len(e), t)
        width = max(len(e) for e in ids)
        if self._pad_length is not None:
            width = max(width, self._pad_length)
        out = np.full((len(ids), width), self._pad_id, dtype=np.int64)  # (N, L), right-padded
        mask = np.zeros((len(ids), width), dtype=np.int64)  # (N, L)
        for i, e in enumerate(ids):
            out[i, : len(e)] = e
            mask[i, : len(e)] = 1
        return out, mask


def _setting(obj: Any, name: str, default: Any) -> Any:
    """A field of a tokenizers padding/truncation setting: a dict in 0.x, an object in 1.x."""
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


# --------------------------------------------------------------------------- images


def prepare_image(pixels: np.ndarray, crop_fraction: float = CROP_FRACTION, size: int = IMAGE_SIZE) -> np.ndarray:
    """One decoded image → (size, size, 3) float32 RGB in [0, 1].

    ``pixels``: (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA, uint8 (0..255) or float in
    [0, 1]. Alpha is composited over white. The centre square of side
    ``crop_fraction · min(H, W)`` is resized to ``size``² with bicubic filtering
    (EfficientNet's evaluation preprocessing), so the aspect ratio is kept and the edges
    of a non-square image are cut.
    """
    Image = _require("PIL.Image", "pillow", "image preprocessing")
    a = np.asarray(pixels)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4) or min(a.shape[:2]) < 1:
        raise PromptError(None, f"image must be (H, W), (H, W, 3) or (H, W, 4), got shape {a.shape}")
    if not 0.0 < crop_fraction <= 1.0:
        raise PromptError(None, f"crop_fraction must be in (0, 1], got {crop_fraction}")
    if a.dtype == np.uint8:
        f = a.astype(np.float32) / 255.0
    elif np.issubdtype(a.dtype, np.floating):
        f = a.astype(np.float32)
        if not np.all(np.isfinite(f)) or f.min() < 0.0 or f.max() > 1.0:
            raise PromptError(None, "float image values must be finite and in [0, 1]")
    else:
        raise PromptError(None, f"image dtype must be uint8 or float, got {a.dtype}")
    if f.shape[2] == 4:
        alpha = f[..., 3:]
        f = f[..., :3] * alpha + (1.0 - alpha)  # over white
    elif f.shape[2] == 1:
        f = np.repeat(f, 3, axis=2)
    h, w = f.shape[:2]
    side = min(h, w) * crop_fraction
    box = ((w - side) / 2, (h - side) / 2, (w + side) / 2, (h + side) / 2)
    chans = [
        np.asarray(Image.fromarray(np.ascontiguousarray(f[..., c])).resize((size, size), Image.BICUBIC, box=box))
        for c in range(3)
    ]
    return np.clip(np.stack(chans, axis=-1), 0.0, 1.0).astype(np.float32)  # (size, size, 3)


def load_image(path: PathLike, crop_fraction: float = CROP_FRACTION) -> np.ndarray:
    """Read an image file (anything Pillow reads) → (224, 224, 3) float32 RGB in [0, 1].

    EXIF orientation is applied, palette/grey/CMYK images become RGB, transparency is
    composited over white, then :func:`prepare_image` centre-crops and resizes.

    Checked before anything is decoded: the file (regular, at most ``limits.MAX_INPUT_BYTES``)
    and its pixel count from the header (at most ``limits.MAX_IMAGE_PIXELS``, without
    Pillow's DecompressionBombWarning); a PNG must be whole (every chunk's CRC and a whole
    IEND chunk: Pillow decodes one cut after its image data). A large image is decoded at a reduced
    scale where the format allows it (JPEG) and shrunk by an integer box filter to at
    least ``2 · 224`` pixels across the crop before it becomes a float array, so memory
    stays near the decoded bytes.
    """
    Image = _require("PIL.Image", "pillow", "image loading")
    ImageOps = _require("PIL.ImageOps", "pillow", "image loading")
    path = os.fspath(path)
    _check_image_file(path, "image")
    try:
        with _open_image(Image, path) as im:
            if im.format == "PNG":
                im.verify()  # reads to IEND checking CRCs; the image must be reopened after it
                _check_png_end(path)
        with _open_image(Image, path) as im:
            reduce = _reduce_factor(im.size, crop_fraction)
            if reduce > 1 and im.format == "JPEG":
                im.draft("RGB", (im.size[0] // reduce, im.size[1] // reduce))  # decode at 1/2, 1/4 or 1/8
                reduce = _reduce_factor(im.size, crop_fraction)
            if reduce > 1:  # shrink first: the copies below are then small
                im = im.reduce(reduce) if im.mode in _REDUCIBLE else _to_rgb(im).reduce(reduce)
            ImageOps.exif_transpose(im, in_place=True)
            pixels = np.asarray(_to_rgb(im))
    except PromptError:
        raise
    except FileNotFoundError as e:
        raise PromptError(path, "image file not found") from e
    except _DECODE_ERRORS + (Image.DecompressionBombError,) as e:
        # UnidentifiedImageError is an OSError; truncated or corrupt files raise any of these
        raise PromptError(path, f"cannot read image: {_first_line(e)}") from e
    try:
        return prepare_image(pixels, crop_fraction)
    except PromptError as e:
        raise PromptError(path, e.problem) from e


#: Pillow modes ``Image.reduce`` takes
_REDUCIBLE = ("L", "LA", "RGB", "RGBA", "RGBX", "La", "RGBa", "I", "F")


def _to_rgb(im: Any) -> Any:
    """RGBA where the image has transparency, else RGB (palette, grey, CMYK, ...)."""
    return im.convert("RGBA") if ("A" in im.getbands() or "transparency" in im.info) else im.convert("RGB")


def _open_image(Image: Any, path: str):
    """``Image.open(path)`` (lazy: the header only) with its size checked against
    ``limits.MAX_IMAGE_PIXELS``; Pillow's own DecompressionBombWarning is silenced, since
    this check is stricter and speaks first. ``PromptError`` over the limit."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        im = Image.open(path)
    try:
        _check_pixels(path, im.size)
    except PromptError:
        im.close()
        raise
    return im


#: a PNG's last chunk, whole: length 0, "IEND", its CRC
_PNG_IEND = b"\0\0\0\0IEND\xaeB`\x82"


def _check_png_end(path: str, tail: int = 4096) -> None:
    """``PromptError`` unless the PNG's whole IEND chunk lies in its last ``tail`` bytes
    (``Image.verify`` stops at IEND's type, before its CRC: a file cut there passed)."""
    with open(path, "rb") as f:
        f.seek(max(0, os.fstat(f.fileno()).st_size - tail))
        if _PNG_IEND not in f.read(tail):
            raise PromptError(path, "cannot read image: truncated PNG (no whole IEND chunk at its end)")


def _reduce_factor(size: Sequence[int], crop_fraction: float, size_out: int = IMAGE_SIZE) -> int:
    """The integer factor an image of ``size`` (w, h) can be shrunk by while its centre
    crop keeps at least ``2 · size_out`` pixels across (1: not shrunk)."""
    side = min(int(size[0]), int(size[1])) * crop_fraction
    return max(1, int(side // (2 * size_out)))


#: What Pillow / imageio raise on corrupt or truncated files (their plugins parse headers
#: with ``struct`` and index tables without checking them first).
_DECODE_ERRORS = (OSError, ValueError, RuntimeError, IndexError, KeyError, TypeError, SyntaxError, EOFError,
                  ZeroDivisionError, struct.error)


def _first_line(e: BaseException) -> str:
    """The first line of an error (ffmpeg appends its whole log), or its type."""
    return (str(e).strip().splitlines() or [type(e).__name__])[0][:200]


def _check_image_file(path: str, what: str) -> None:
    """A missing file, a FIFO or device (Pillow would block reading it), or a file over
    ``limits.MAX_INPUT_BYTES`` is a ``PromptError``."""
    import stat

    from motions_runtime import limits

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise PromptError(path, f"{what} file not found") from None
    except OSError as e:
        raise PromptError(path, f"cannot read {what}: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise PromptError(path, f"the {what} is not a regular file")
    if st.st_size > limits.MAX_INPUT_BYTES:
        raise PromptError(path, f"{what} of {st.st_size} bytes is over the limit of {limits.MAX_INPUT_BYTES} bytes")


def _check_pixels(path: str, size: Sequence[int]) -> None:
    """``PromptError`` for an image (or video frame) of ``size`` (w, h) over
    ``limits.MAX_IMAGE_PIXELS``, before it is decoded."""
    from motions_runtime import limits

    w, h = int(size[0]), int(size[1])
    if w < 1 or h < 1 or w * h > limits.MAX_IMAGE_PIXELS:
        raise PromptError(path, f"image of {w} x {h} pixels is outside 1..{limits.MAX_IMAGE_PIXELS} pixels "
                                f"(docs/reliability.md)")


def image_to_input(img: np.ndarray) -> np.ndarray:
    """(224, 224, 3) or (N, 224, 224, 3) RGB in [0, 1] → (N, 3, 224, 224) float32 scaled
    as EfficientNet-Lite was trained: ``(x·255 − 127) / 128`` (≈ [−1, 1])."""
    a = np.asarray(img, dtype=np.float32)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[1:] != (IMAGE_SIZE, IMAGE_SIZE, 3):
        s = IMAGE_SIZE
        raise PromptError(None, f"image must be ({s}, {s}, 3) or (N, {s}, {s}, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise PromptError(None, "image holds NaN or infinite values")
    x = (a * 255.0 - 127.0) / 128.0
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2), dtype=np.float32)  # (N, 3, H, W)


# --------------------------------------------------------------------------- video


def video_frame_indices(n_total: int, n: int = N_VIDEO_FRAMES) -> np.ndarray:
    """``n`` evenly spaced frame indices of a clip of ``n_total`` frames: the centres of
    ``n`` equal segments (so fades at the very start and end are skipped); repeats
    frames when the clip is shorter than ``n``."""
    if n < 1 or n_total < 1:
        raise PromptError(None, f"need n >= 1 and at least one frame, got n={n}, frames={n_total}")
    return np.minimum(((np.arange(n) + 0.5) * n_total / n).astype(np.int64), n_total - 1)


def load_video_frames(path: PathLike, n: int = N_VIDEO_FRAMES, crop_fraction: float = CROP_FRACTION) -> np.ndarray:
    """Decode a video or animated image and return ``n`` evenly spaced frames, each
    prepared like an image prompt: (n, 224, 224, 3) float32 RGB in [0, 1].

    GIF/APNG/WebP go through Pillow, MP4/MOV/AVI/WebM through imageio-ffmpeg. When the
    container does not state its frame count (MP4), the file is decoded twice: once to
    count, once to pick the frames; only the picked frames are kept in memory.
    """
    iio = _require("imageio.v3", "imageio", "video loading")
    path = os.fspath(path)
    _check_image_file(path, "video")
    if os.path.splitext(path)[1].lower() in FFMPEG_SUFFIXES:
        try:
            _require("imageio_ffmpeg", "imageio-ffmpeg", "MP4/MOV/AVI/WebM/MKV video", extra="video")
        except PromptDependencyError as e:
            raise PromptDependencyError(path, e.problem) from None
    _check_first_frame(path)
    try:
        with _pillow_pixel_limit():
            n_total = _count_frames(iio, path)
            want = video_frame_indices(n_total, n)
            picked: dict[int, np.ndarray] = {}
            for i, frame in enumerate(iio.imiter(path)):
                if i in want:
                    _check_pixels(path, (frame.shape[1], frame.shape[0]) if frame.ndim >= 2 else (0, 0))
                    picked[i] = prepare_image(frame, crop_fraction)
                if i >= want[-1]:
                    break
    except PromptError as e:
        raise PromptError(path, e.problem) from e
    except _DECODE_ERRORS + _bomb_errors() as e:
        raise PromptError(path, f"cannot read video: {_first_line(e)}") from e
    missing = [int(i) for i in want if int(i) not in picked]
    if missing:
        raise PromptError(path, f"video ended early: frames {missing} of {n_total} could not be decoded")
    return np.stack([picked[int(i)] for i in want])  # (n, 224, 224, 3)


def _bomb_errors() -> tuple:
    try:
        from PIL import Image
    except ImportError:
        return ()
    return (Image.DecompressionBombError,)


@contextlib.contextmanager
def _pillow_pixel_limit():
    """Pillow refuses frames over ``limits.MAX_IMAGE_PIXELS`` while decoding (it raises at
    twice its ``MAX_IMAGE_PIXELS``); restored afterwards."""
    from motions_runtime import limits

    try:
        from PIL import Image
    except ImportError:
        yield
        return
    old = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = limits.MAX_IMAGE_PIXELS // 2
    try:
        yield
    finally:
        Image.MAX_IMAGE_PIXELS = old


def _check_first_frame(path: str) -> None:
    """Pixel limit of a Pillow-readable animation (GIF, APNG, WebP) from its header."""
    try:
        from PIL import Image
    except ImportError:
        return
    try:
        with _open_image(Image, path):
            pass
    except PromptError:
        raise
    except _DECODE_ERRORS + (Image.DecompressionBombError,):
        return  # not a Pillow format (MP4, ...): imageio's properties are checked instead


def _count_frames(iio: Any, path: str) -> int:
    from motions_runtime import limits

    props = iio.improps(path)
    shape = tuple(props.shape)
    if len(shape) >= 3:
        hw = shape[1:3] if (props.n_images is not None or len(shape) == 4) else shape[:2]
        _check_pixels(path, (hw[1], hw[0]))
    count = props.n_images
    if count is not None and np.isfinite(count) and count > limits.MAX_VIDEO_FRAMES:
        raise PromptError(path, f"video of {count} frames is over the limit of {limits.MAX_VIDEO_FRAMES}")
    if count is not None and np.isfinite(count) and count >= 1:
        return int(count)
    if props.n_images is None and len(props.shape) == 3:  # a still image: one frame
        return 1
    total = 0
    for _ in iio.imiter(path):
        total += 1
        if total > limits.MAX_VIDEO_FRAMES:
            raise PromptError(path, f"video of more than {limits.MAX_VIDEO_FRAMES} frames is over the limit")
    if total < 1:
        raise PromptError(path, "video has no frames")
    return total


# --------------------------------------------------------------------------- ConSE


def conse(probs: np.ndarray, class_text_emb: np.ndarray, k: int = CONSE_K) -> np.ndarray:
    """ConSE embedding (Norouzi et al. 2014, eq. 1): ``f(x) = Σ_{t≤k} p(y_t|x) s(y_t)`` over
    the ``k`` most probable classes ``y_t``, L2-normalised (so the 1/Z of the paper drops).

    probs (..., C) class probabilities; class_text_emb (C, D) text embeddings of the class
    names → (..., D) float32 unit vectors.
    """
    p = np.asarray(probs, dtype=np.float64)
    e = np.asarray(class_text_emb, dtype=np.float64)
    if e.ndim != 2 or p.ndim < 1 or p.shape[-1] != e.shape[0]:
        raise PromptError(None, f"conse: probs (..., C) and class_text_emb (C, D) disagree: {p.shape} vs {e.shape}")
    if not 1 <= k <= e.shape[0]:
        raise PromptError(None, f"conse: k must be in [1, {e.shape[0]}], got {k}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(e))):
        raise PromptError(None, "conse: probabilities or embeddings hold NaN/inf")
    top = conse_top_classes(p, k)  # (..., k)
    w = np.take_along_axis(p, top, axis=-1)  # (..., k)
    f = np.einsum("...k,...kd->...d", w, e[top])  # (..., D)
    norm = np.linalg.norm(f, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise PromptError(None, "conse: zero feature (all top-k probabilities are zero)")
    return (f / norm).astype(np.float32)


def conse_top_classes(probs: np.ndarray, k: int = CONSE_K) -> np.ndarray:
    """Indices (..., k) of the ``k`` most probable classes that :func:`conse` mixes (in no
    particular order): callers may embed only these class names."""
    p = np.asarray(probs)
    return np.argpartition(-p, k - 1, axis=-1)[..., :k]


@lru_cache(maxsize=2)
def _class_lines() -> tuple[str, ...]:
    text = resources.files(__package__).joinpath("data", "imagenet_classes.txt").read_text(encoding="utf-8")
    lines = tuple(line.strip() for line in text.splitlines() if line.strip())
    if len(lines) != N_IMAGENET_CLASSES:
        raise FormatError("motions_runtime/data/imagenet_classes.txt", f"expected 1000 class names, found {len(lines)}")
    return lines


def imagenet_class_names(synonyms: bool = False) -> list[str]:
    """The 1000 ImageNet-1k class names in index order (WordNet lemmas, from timm).

    ``synonyms=False``: the first lemma of each class ("great white shark");
    ``True``: the whole lemma list ("great white shark, white shark, man-eater, ...").
    Two first lemmas repeat (``crane`` 134 bird / 517 machine, ``maillot`` 638 / 639).
    """
    lines = _class_lines()
    return list(lines) if synonyms else [line.split(",")[0].strip() for line in lines]
