"""The warm library API: a bundle loaded once, clips generated in memory.

``Stylizer(bundle_dir)`` verifies the bundle (sha256 of every file) and loads what sampling
needs once: the manifest's skeleton, layout, schedule and norm stats, the denoiser's ONNX
Runtime session and the prompt encoder (``prompt_encoding.PromptEncoder``: its text encoder
and style bank load on first use). ``generate(prompt, ...)`` then samples, decodes and
post-processes (``footplant.finish_clip``) without touching disk; style codes are kept in an
LRU cache keyed by the prompt (a file prompt by its path, size and modification time), so
an engine that asks for the same style again pays only the sampler.

``motions-runtime stylize`` and ``stylize.stylize`` go through this class: the CLI is a
Stylizer built for one call.

Example::

    from motions_runtime.stylizer import Stylizer
    from motions_runtime.prompt_encoding import Prompt

    st = Stylizer("models/bundles/wuson-walk")
    clips = st.generate(Prompt.text("an old man walking"), frames=240, seed=3)  # list[Motion]
"""

from __future__ import annotations

import logging
import os
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from motions_runtime import diffusion as dif
from motions_runtime.bundle import Manifest, verify_bundle
from motions_runtime.footplant import RootMotion, finish_clip
from motions_runtime.motion import Motion
from motions_runtime.onnx_session import Graph, Optimization
from motions_runtime.prompt_encoding import Prompt, PromptEncoder, StyleCode
from motions_runtime.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["Stylizer", "PROMPT_CACHE"]

#: Style codes a Stylizer keeps (least recently used dropped first).
PROMPT_CACHE = 64


#: How a chain starts (``Stylizer.generate``'s ``init``): pure noise, or a matching-engine
#: variation of the training clip noised to ``INIT_STRENGTH``.
INITS = ("noise", "matching")
#: The share of the schedule a matching init is noised to. Measured 2026-12-21 on the
#: canonical human (docs/notebook.md): 0.3, 0.5 and 0.7 give the same style changes; at 0.5
#: a neutral prompt keeps every trait within 0.5 SD of the source, at 1.0 (pure noise) the
#: cadence falls 4.2 SD.
INIT_STRENGTH = 0.5


def matching_init(manifest, example: Motion, skeleton: Skeleton, frames: int, variations: int,
                  seed: int) -> np.ndarray:
    """The normalised features (variations, frames, D) of ``variations`` matching-engine
    clips of ``example`` in its own style (``matching.matching_motions`` at intensity 0,
    seed ``seed``) on ``skeleton`` at the bundle's fps: the init of a chain."""
    from motions_runtime.features import motion_to_features
    from motions_runtime.matching import matching_motions

    layout, norm = manifest.build_layout(), manifest.build_norm()
    clips = matching_motions(example, "neutral", frames=frames, variations=variations, seed=seed, intensity=0.0,
                             fps=float(manifest.fps))
    feats = [norm.normalize(motion_to_features(c.replace(skeleton=skeleton), float(manifest.length_unit), layout))
             for c in clips]
    return np.stack(feats).astype(np.float64)


class Stylizer:
    """A character bundle loaded once (module docstring).

    Args:
        bundle_dir: the bundle directory.
        skeleton: decode on this skeleton (the character's own: its base and offsets) when
            its joint names are the bundle's in the bundle's order; None: the bundle's.
        encoders_dir: the prompt encoders (text / image / video prompts; None: the
            shipped ones).
        optimization: ONNX Runtime graph optimisation level.
        expect_bundle_sha256: refuse a bundle whose id differs (``stylize.check_bundle_id``).
        lazy: load the denoiser on the first ``generate`` instead of now.
        prompt_cache: style codes kept (LRU).
        threads: the denoiser's ORT intra-op threads (None: one per physical core).

    Raises:
        BundleError: a missing or tampered bundle; StylizeError: a bad expected id.
    """

    def __init__(self, bundle_dir: str | os.PathLike, *, skeleton: Skeleton | None = None,
                 encoders_dir: str | os.PathLike | None = None, optimization: Optimization = Optimization.ALL,
                 expect_bundle_sha256: str | None = None, lazy: bool = False,
                 prompt_cache: int = PROMPT_CACHE, threads: int | None = None) -> None:
        from motions_runtime.stylize import check_bundle_id

        manifest = verify_bundle(Path(bundle_dir))  # sha256 of every file before anything is loaded
        check_bundle_id(manifest, expect_bundle_sha256)
        self._setup(manifest, skeleton, encoders_dir, optimization, lazy, prompt_cache, threads)

    @classmethod
    def from_manifest(cls, manifest: Manifest, *, skeleton: Skeleton | None = None,
                      encoders_dir: str | os.PathLike | None = None, optimization: Optimization = Optimization.ALL,
                      lazy: bool = False, prompt_cache: int = PROMPT_CACHE,
                      threads: int | None = None) -> "Stylizer":
        """A Stylizer on a manifest the caller has already verified (``bundle.verify_bundle``)."""
        self = cls.__new__(cls)
        self._setup(manifest, skeleton, encoders_dir, optimization, lazy, prompt_cache, threads)
        return self

    def _setup(self, manifest: Manifest, skeleton: Skeleton | None, encoders_dir, optimization: Optimization,
               lazy: bool, prompt_cache: int, threads: int | None) -> None:
        self.manifest = manifest
        self.threads = threads
        self.optimization = optimization
        bundle_sk = manifest.build_skeleton()
        self.skeleton = skeleton if skeleton is not None and tuple(skeleton.names) == tuple(bundle_sk.names) else bundle_sk
        self.encoder = PromptEncoder(manifest, encoders_dir, optimization=optimization)
        self._denoiser: Graph | None = None
        self._codes: OrderedDict[tuple, StyleCode] = OrderedDict()
        self._cache_size = max(0, int(prompt_cache))
        if not lazy:
            _ = self.denoiser

    @property
    def denoiser(self) -> Graph:
        """The denoiser's ORT session (loaded once)."""
        if self._denoiser is None:
            self._denoiser = Graph.from_manifest_entry(self.manifest.path, self.manifest.graphs["denoiser"],
                                                       optimization=self.optimization, threads=self.threads)
        return self._denoiser

    @property
    def fps(self) -> float:
        return float(self.manifest.fps)

    # ------------------------------------------------------------------ prompts
    @staticmethod
    def _key(prompt: Prompt) -> tuple:
        if prompt.kind.value == "text":
            return ("text", prompt.value)
        try:
            st = os.stat(prompt.value)
            return (prompt.kind.value, os.path.abspath(prompt.value), st.st_size, st.st_mtime_ns)
        except OSError:
            return (prompt.kind.value, os.path.abspath(prompt.value), None, None)

    def encode(self, prompt: Prompt) -> StyleCode:
        """The prompt's style code (``PromptEncoder.encode``), from the LRU cache when the
        same prompt was encoded before."""
        key = self._key(prompt)
        code = self._codes.get(key)
        if code is not None:
            self._codes.move_to_end(key)
            return code
        code = self.encoder.encode(prompt)
        if self._cache_size:
            self._codes[key] = code
            while len(self._codes) > self._cache_size:
                self._codes.popitem(last=False)
        return code

    # ------------------------------------------------------------------ sampling
    def generate(self, prompt: Prompt, *, frames: int | None = None, seconds: float | None = None, seed: int = 0,
                 variations: int = 1, alpha: float | None = None, steps: int | None = None,
                 sampler: str | dif.Sampler | None = None, eta: float | None = None, guidance: float | None = None,
                 plant_feet: bool = True, root_motion: str | RootMotion = "keep", in_place: bool = False,
                 loop: bool = False, names: Sequence[str] | None = None, noise: np.ndarray | None = None,
                 on_noise: Callable[[np.ndarray], None] | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 on_style: Callable[[StyleCode], None] | None = None, init: str = "noise",
                 strength: float = INIT_STRENGTH, example: Motion | None = None) -> list[Motion]:
        """``variations`` clips of ``prompt``'s style, in memory.

        Args: as ``stylize.stylize`` (frames >= ``MIN_FRAMES`` or seconds; None takes the
        manifest's ``sampler_defaults``, frames 2 × the training clip); ``names``: one per
        variation (default ``<stylize.default_name(prompt)>_<i>``). ``init`` "matching":
        each chain starts from a matching-engine variation of ``example`` (the bundle's
        training clip on ``self.skeleton``; its own style, same seed) noised to ``strength``
        (``diffusion.sample``'s ``init``): the clip keeps that variation's rhythm and the
        denoiser redraws its style; "noise" (the default): from pure noise.

        Returns:
            ``variations`` Motions on ``self.skeleton`` at the bundle's fps (F frames, F + 1
            with ``loop``), feet planted where the character has feet and ``plant_feet``.

        Raises:
            StylizeError (settings), PromptError / FormatError (the prompt), BundleError.
        """
        from motions_runtime.stylize import (MIN_FRAMES, StylizeError, _root_mode, default_name, resolve_settings,
                                             sample_motions)

        if not isinstance(prompt, Prompt):
            raise StylizeError(f"prompt must be a Prompt, got {type(prompt).__name__}")
        mode = _root_mode(root_motion, in_place)
        if seconds is not None:
            if frames is not None:
                raise StylizeError("give frames or seconds, not both")
            frames = int(round(float(seconds) * self.fps))
            if frames < MIN_FRAMES:
                raise StylizeError(f"{seconds:g} s is {frames} frames at {self.fps:g} fps; "
                                   f"at least {MIN_FRAMES} frames are needed")
        settings = resolve_settings(self.manifest, frames=frames, variations=variations, seed=seed, alpha=alpha,
                                    steps=steps, sampler=sampler, eta=eta, in_place=in_place, guidance=guidance)
        code = self.encode(prompt)
        if on_style is not None:
            on_style(code)
        if names is None:
            base = default_name(prompt)
            names = [f"{base}_{i}" for i in range(settings.variations)]
        elif len(names) != settings.variations:
            raise StylizeError(f"{len(names)} names for {settings.variations} variations")
        log.info("sampling %d x %d frames (%s, %d steps, alpha %g, seed %d)", settings.variations, settings.frames,
                 settings.sampler.value, settings.steps, settings.alpha, settings.seed)
        start = None
        if init not in INITS:
            raise StylizeError(f"init must be one of {list(INITS)}, got {init!r}")
        if init == "matching":
            if example is None:
                raise StylizeError("init 'matching' needs the bundle's training clip (example=)")
            if loop:
                raise StylizeError("init 'matching' makes no loop: drop --loop or --init matching")
            start = matching_init(self.manifest, example, self.skeleton, settings.frames, settings.variations,
                                  settings.seed)
        motions = sample_motions(self.manifest, self.denoiser, code, self.skeleton, settings, progress=progress,
                                 names=list(names), loop=loop, noise=noise, on_noise=on_noise, init=start,
                                 strength=strength)
        return [finish_clip(m, plant=plant_feet, root_motion=mode, loop=loop) for m in motions]
