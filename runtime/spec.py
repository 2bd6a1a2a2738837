"""The contract between training, export and the runtime: :class:`CharacterSpec`.

Everything a trained character model needs besides its weights to turn network outputs
into a motion (and the runtime needs to drive the exported graphs) is one frozen value:

    skeleton        the character's joints (names, parents, offsets, rest pose, base)
    layout          the feature layout (N·6 rotations, vx vz y, the translated joints)
    norm            the per-channel feature normalisation (mean, std)
    schedule        the diffusion noise schedule (plain data, ``diffusion.Schedule``)
    fps             frames per second of the features
    length_unit     the character length unit that positions are divided by
    prediction      what the network predicts (``diffusion.Prediction``)
    source_frames   frames of the training clip at ``fps``
    body_parts      the five body parts (+ props) as joint names (``bodyparts.BodyParts.named``)

Training writes it into every checkpoint (``extra["spec"]``), the exporter writes its
fields into the bundle manifest (:meth:`to_manifest`: the manifest's keys of format 1,
unchanged), and ``bundle.Manifest`` holds the one it reads back (:meth:`from_manifest`).
:meth:`from_dict` refuses unknown keys and names missing ones; checkpoints written
before the spec existed are read by the one legacy reader, :func:`spec_from_legacy_extra`.

Also the one home of the constants training and the runtime must agree on:
:data:`CANONICAL_FPS` and :data:`MIN_FRAMES`. Numpy only (no torch: tests/torchless.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from motions_runtime.diffusion import Prediction, Schedule
from motions_runtime.errors import MotionsError
from motions_runtime.features import FeatureLayout, NormStats
from motions_runtime.skeleton import Skeleton

__all__ = ["CANONICAL_FPS", "MIN_FRAMES", "SPEC_FORMAT", "CharacterSpec", "SpecError", "spec_from_legacy_extra"]

#: frames per second of canonical (human, style) motion: the style library's windows, the
#: prompt motions and every training clip are resampled to it (DESIGN §3).
CANONICAL_FPS = 30.0
#: the shortest clip a character model trains on or generates (the QnA windows and the
#: temporal resize need a few frames; the runtime's ``stylize`` refuses shorter requests).
MIN_FRAMES = 8
#: the format tag of :meth:`CharacterSpec.to_dict`
SPEC_FORMAT = "motions-character-spec/1"

_FIELDS = ("skeleton", "feature_layout", "norm", "schedule", "fps", "length_unit", "prediction",
           "source_frames", "body_parts")


class SpecError(MotionsError):
    """A character spec is malformed: missing or unknown fields, or bad values."""


@dataclass(frozen=True, eq=False)
class CharacterSpec:
    """What travels with a character model's weights (module docstring). Validated at
    construction: the layout, norm stats and skeleton must agree on the joint count and
    the channel count."""

    skeleton: Skeleton
    layout: FeatureLayout
    norm: NormStats
    schedule: Schedule
    fps: float
    length_unit: float
    prediction: Prediction
    source_frames: int
    body_parts: Mapping[str, tuple[str, ...]]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "fps", float(self.fps))
        s(self, "length_unit", float(self.length_unit))
        s(self, "source_frames", int(self.source_frames))
        s(self, "prediction", Prediction(self.prediction))
        s(self, "body_parts", {str(k): tuple(str(n) for n in v) for k, v in dict(self.body_parts).items()})
        if self.layout.num_joints != self.skeleton.num_joints:
            raise SpecError(f"character spec: layout has {self.layout.num_joints} joints, the skeleton "
                            f"{self.skeleton.num_joints}")
        if self.norm.dim != self.layout.dim:
            raise SpecError(f"character spec: norm stats have {self.norm.dim} channels, the layout {self.layout.dim}")
        if not self.fps > 0 or not self.length_unit > 0:
            raise SpecError(f"character spec: fps and length_unit must be positive, got {self.fps}, "
                            f"{self.length_unit}")
        if self.source_frames < 1:
            raise SpecError(f"character spec: source_frames must be >= 1, got {self.source_frames}")

    @property
    def dim(self) -> int:
        """Feature channels per frame (``layout.dim``)."""
        return self.layout.dim

    # ------------------------------------------------------------------ dicts
    def to_dict(self) -> dict[str, Any]:
        """JSON-safe, with the format tag ``SPEC_FORMAT`` (what checkpoints store)."""
        return {"format": SPEC_FORMAT, **self._fields()}

    def _fields(self) -> dict[str, Any]:
        return {"skeleton": self.skeleton.to_dict(), "feature_layout": self.layout.to_dict(),
                "norm": self.norm.to_dict(), "schedule": self.schedule.to_dict(), "fps": self.fps,
                "length_unit": self.length_unit, "prediction": self.prediction.value,
                "source_frames": self.source_frames, "body_parts": {k: list(v) for k, v in self.body_parts.items()}}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "character spec") -> "CharacterSpec":
        """Inverse of :meth:`to_dict`. Raises :class:`SpecError` naming ``where``, the
        missing or unknown keys, or the field that does not parse."""
        if not isinstance(d, Mapping):
            raise SpecError(f"{where}: expected an object, got {type(d).__name__}")
        if d.get("format") != SPEC_FORMAT:
            raise SpecError(f"{where}: format is {d.get('format')!r}, expected {SPEC_FORMAT!r}")
        keys = set(d) - {"format"}
        missing = [k for k in _FIELDS if k not in keys]
        unknown = sorted(keys - set(_FIELDS))
        if missing or unknown:
            raise SpecError(f"{where}: missing keys {missing}, unknown keys {unknown}")
        return cls._build(d, where)

    @classmethod
    def _build(cls, d: Mapping[str, Any], where: str) -> "CharacterSpec":
        try:
            return cls(Skeleton.from_dict(d["skeleton"]), FeatureLayout.from_dict(d["feature_layout"]),
                       NormStats.from_dict(d["norm"]), Schedule.from_dict(d["schedule"]), d["fps"],
                       d["length_unit"], Prediction(d["prediction"]), d["source_frames"], d["body_parts"])
        except SpecError:
            raise
        except (MotionsError, ValueError, TypeError, KeyError, IndexError) as e:
            raise SpecError(f"{where}: {e}") from None

    # ------------------------------------------------------------------ manifests
    def to_manifest(self) -> dict[str, Any]:
        """The manifest keys the spec fills (bundle format 1): its fields at the top level,
        except ``source_frames``, which lives under ``character``."""
        f = self._fields()
        return {k: v for k, v in f.items() if k != "source_frames"}

    @classmethod
    def from_manifest(cls, d: Mapping[str, Any], where: str = "manifest.json") -> "CharacterSpec":
        """The spec of a bundle manifest (inverse of :meth:`to_manifest` plus
        ``character.source_frames``)."""
        fields = {k: d[k] for k in _FIELDS if k != "source_frames" and k in d}
        fields["source_frames"] = (d.get("character") or {}).get("source_frames")
        missing = [k for k, v in fields.items() if v is None] + [k for k in _FIELDS if k not in fields]
        if missing:
            raise SpecError(f"{where}: missing keys {missing}")
        return cls._build(fields, where)


# ----------------------------------------------------------------------------- legacy
def spec_from_legacy_extra(extra: Mapping[str, Any], where: str = "checkpoint") -> CharacterSpec:
    """LEGACY READER (checkpoints ``motions-tsd/1`` and ``motions-sinmdm/1``, written before
    the spec existed, e.g. the committed runs in models/characters/): the spec from the
    flat ``extra`` keys ``skeleton, layout, norm_mean, norm_std, schedule, fps,
    length_unit, prediction, source_frames, body_parts``.

    The explicit mappings: ``layout`` → ``feature_layout``; ``norm_mean``/``norm_std`` →
    ``norm``; a SinMDM checkpoint has no ``layout`` (read as the N·6+3 layout), no
    ``prediction`` (SinMDM always predicted x0) and no ``body_parts`` (computed from the
    skeleton, as training computes them)."""
    missing = [k for k in ("skeleton", "norm_mean", "norm_std", "schedule", "fps", "length_unit", "source_frames")
               if k not in extra]
    if missing:
        raise SpecError(f"{where}: legacy checkpoint metadata lacks {missing}")
    try:
        sk = Skeleton.from_dict(extra["skeleton"])
    except MotionsError as e:
        raise SpecError(f"{where}: {e}") from None
    body = extra.get("body_parts")
    if body is None:
        from motions_runtime.bodyparts import body_parts

        body = body_parts(sk).named(sk)
    d = {"skeleton": extra["skeleton"], "feature_layout": extra.get("layout", {"num_joints": sk.num_joints}),
         "norm": {"mean": extra["norm_mean"], "std": extra["norm_std"]}, "schedule": extra["schedule"],
         "fps": extra["fps"], "length_unit": extra["length_unit"],
         "prediction": extra.get("prediction", Prediction.X0.value), "source_frames": extra["source_frames"],
         "body_parts": body}
    return CharacterSpec._build(d, where)
