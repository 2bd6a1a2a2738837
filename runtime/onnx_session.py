"""ONNX Runtime sessions for the shipped graphs, checked against what the manifest says.

One place creates every ``onnxruntime.InferenceSession`` of the runtime:

- providers are explicit, ``["CPUExecutionProvider"]`` (no silent fall-back to whatever
  accelerator a wheel happens to carry; the bundle's parity figures are CPU figures);
- the graph optimisation level is a parameter (:class:`Optimization`, default ``ALL``;
  the shipped graphs are unoptimised fp32, DESIGN §8; measured, ORT's optimiser changes
  little for our graphs (795 -> 790 nodes, ALL and DISABLE within noise,
  docs/performance.md); ``DISABLE`` runs the graph node by node as an engine would);
- the session's inputs and outputs (names, element types, shapes with the dynamic axes
  named ``batch`` / ``frames`` / ...) must equal the manifest's ``graphs.<name>``
  entry, else :class:`GraphIOError` lists every difference;
- :meth:`Graph.run` checks the feeds (names, dtype, rank, static sizes, one value per
  named dynamic axis across the inputs) before ORT sees them, and turns ORT's own
  exceptions into :class:`GraphIOError`, so bad input never ends in a deep ORT trace.
"""

from __future__ import annotations

import enum
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import onnxruntime as ort
from onnxruntime.capi import onnxruntime_pybind11_state as _ort_state

from motions_runtime.errors import FormatError

log = logging.getLogger(__name__)

PROVIDERS = ("CPUExecutionProvider",)

#: Every exception class ONNX Runtime's binding raises (they derive from Exception only).
_ORT_ERRORS: tuple[type[BaseException], ...] = tuple(
    c for c in vars(_ort_state).values() if isinstance(c, type) and issubclass(c, Exception)
) + (RuntimeError,)

#: ONNX element type strings as ORT reports them -> numpy dtype names (the manifest's).
_ORT_TYPES = {"tensor(float)": "float32", "tensor(int64)": "int64", "tensor(int32)": "int32",
              "tensor(double)": "float64", "tensor(bool)": "bool"}


class GraphIOError(FormatError):
    """A graph cannot be loaded, does not match its manifest entry, or was fed wrong
    inputs; names the ``.onnx`` file and every problem."""


class Optimization(enum.Enum):
    """ORT graph optimisation level (``onnxruntime.GraphOptimizationLevel``)."""

    DISABLE = "disable"
    BASIC = "basic"
    EXTENDED = "extended"
    ALL = "all"

    @property
    def ort_level(self) -> ort.GraphOptimizationLevel:
        return {
            Optimization.DISABLE: ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
            Optimization.BASIC: ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
            Optimization.EXTENDED: ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
            Optimization.ALL: ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
        }[self]


Dim = int | str | None


@dataclass(frozen=True)
class TensorSpec:
    """One graph input or output: ``name``, numpy ``dtype`` name and ``shape`` whose
    entries are ints (static), strings (named dynamic axes, e.g. ``"batch"``) or None
    (dynamic, any name: used for specs not read from a manifest)."""

    name: str
    dtype: str
    shape: tuple[Dim, ...]

    @classmethod
    def from_dict(cls, d: Mapping, where: str) -> "TensorSpec":
        try:
            return cls(str(d["name"]), str(d["dtype"]), tuple(d["shape"]))
        except (KeyError, TypeError) as e:
            raise GraphIOError(where, f"tensor entry {d!r} lacks name/dtype/shape ({e})") from None

    def to_dict(self) -> dict:
        return {"name": self.name, "dtype": self.dtype, "shape": list(self.shape)}


def session_options(optimization: Optimization = Optimization.ALL, threads: int | None = None) -> ort.SessionOptions:
    """SessionOptions with the given optimisation level and intra-op thread count
    (``None``/0 = ORT's default: one per physical core); quiet logging; no memory pattern.

    ORT's memory pattern plans one block for all of a run's intermediates per input shape
    and keeps it: a 3840-frame denoiser step then peaked at 611-730 MB. Without it the CPU
    arena still reuses freed chunks: 433 MB at 3840 frames, 168 MB instead of 213 at 960,
    and time per frame no slower at any length (docs/performance.md, "Long clips")."""
    so = ort.SessionOptions()
    so.graph_optimization_level = Optimization(optimization).ort_level
    if threads:
        so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.log_severity_level = 3  # errors only; ORT warns about unused initialisers etc.
    so.enable_mem_pattern = False
    return so


def _session_specs(values: Sequence) -> tuple[TensorSpec, ...]:
    out = []
    for v in values:
        shape = tuple(d if isinstance(d, (int, str)) else None for d in (v.shape or ()))
        out.append(TensorSpec(v.name, _ORT_TYPES.get(v.type, v.type), shape))
    return tuple(out)


def _diff(kind: str, want: Sequence[TensorSpec], got: Sequence[TensorSpec]) -> list[str]:
    problems = []
    wn, gn = [t.name for t in want], [t.name for t in got]
    if wn != gn:
        problems.append(f"{kind} names are {gn}, the manifest says {wn}")
    by_name = {t.name: t for t in got}
    for w in want:
        g = by_name.get(w.name)
        if g is None:
            continue
        if g.dtype != w.dtype:
            problems.append(f"{kind} {w.name!r} is {g.dtype}, the manifest says {w.dtype}")
        if len(g.shape) != len(w.shape):
            problems.append(f"{kind} {w.name!r} has shape {list(g.shape)}, the manifest says {list(w.shape)}")
            continue
        for ax, (a, b) in enumerate(zip(g.shape, w.shape)):
            if isinstance(b, int) and a != b:
                problems.append(f"{kind} {w.name!r} axis {ax} is {a}, the manifest says {b}")
            elif isinstance(b, str) and isinstance(a, int):
                problems.append(f"{kind} {w.name!r} axis {ax} is fixed at {a}, the manifest says dynamic {b!r}")
            elif isinstance(b, str) and isinstance(a, str) and a != b:
                problems.append(f"{kind} {w.name!r} axis {ax} is the dynamic axis {a!r}, the manifest says {b!r}")
    return problems


class Graph:
    """An ORT session of one shipped graph plus its manifest spec.

    ``Graph(path, inputs, outputs)``; ``graph.run(x_s=..., s=...)`` → dict of outputs.
    """

    def __init__(self, path: str | os.PathLike, inputs: Sequence[TensorSpec], outputs: Sequence[TensorSpec], *,
                 optimization: Optimization = Optimization.ALL, threads: int | None = None):
        self.path = Path(path)
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        if not self.path.is_file():
            raise GraphIOError(self.path, "graph file not found")
        try:
            self.session = ort.InferenceSession(os.fspath(self.path), sess_options=session_options(optimization, threads),
                                                providers=list(PROVIDERS))
        except _ORT_ERRORS as e:
            first = (str(e).strip().splitlines() or [type(e).__name__])[0]
            raise GraphIOError(self.path, f"ONNX Runtime cannot load the graph: {first[:300]}") from None
        problems = (_diff("input", self.inputs, _session_specs(self.session.get_inputs()))
                    + _diff("output", self.outputs, _session_specs(self.session.get_outputs())))
        if problems:
            raise GraphIOError(self.path, "graph does not match the manifest: " + "; ".join(problems))
        self._output_names = [t.name for t in self.outputs]
        log.debug("%s: session ready (%s, optimisation %s)", self.path.name, PROVIDERS[0], Optimization(optimization).value)

    @classmethod
    def from_manifest_entry(cls, bundle_dir: str | os.PathLike, entry: Mapping, **kw) -> "Graph":
        """A graph from a manifest ``graphs.<name>`` entry (``file``, ``inputs``, ``outputs``)."""
        where = os.fspath(bundle_dir)
        try:
            file = entry["file"]
            ins = [TensorSpec.from_dict(d, where) for d in entry["inputs"]]
            outs = [TensorSpec.from_dict(d, where) for d in entry["outputs"]]
        except (KeyError, TypeError) as e:
            raise GraphIOError(where, f"graph entry lacks {e}") from None
        return cls(Path(bundle_dir) / file, ins, outs, **kw)

    def check_feeds(self, feeds: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The feeds as contiguous arrays of the spec's dtypes; raises GraphIOError on a
        missing/extra name, a wrong rank, a wrong static size, or one dynamic axis given
        two sizes (e.g. ``batch`` 2 for ``x_s`` and 3 for ``s``)."""
        names = [t.name for t in self.inputs]
        if set(feeds) != set(names):
            raise GraphIOError(self.path, f"feeds {sorted(feeds)} do not match the inputs {names}")
        dyn: dict[str, tuple[int, str]] = {}
        out = {}
        for spec in self.inputs:
            a = np.asarray(feeds[spec.name])
            if a.dtype.kind != np.dtype(spec.dtype).kind:  # float64 -> float32 is fine, int -> float is not
                raise GraphIOError(self.path, f"input {spec.name!r} is {a.dtype}, expected {spec.dtype}")
            a = np.ascontiguousarray(a, dtype=spec.dtype)
            if a.ndim != len(spec.shape):
                raise GraphIOError(self.path, f"input {spec.name!r} has shape {a.shape}, expected {list(spec.shape)}")
            for ax, (n, want) in enumerate(zip(a.shape, spec.shape)):
                if isinstance(want, int) and n != want:
                    raise GraphIOError(self.path, f"input {spec.name!r} axis {ax} is {n}, expected {want} "
                                                  f"(shape {a.shape} vs {list(spec.shape)})")
                if not isinstance(want, int) and n < 1:
                    raise GraphIOError(self.path, f"input {spec.name!r} has an empty axis {ax} ({want!r})")
                if isinstance(want, str):
                    seen = dyn.setdefault(want, (n, spec.name))
                    if seen[0] != n:
                        raise GraphIOError(self.path, f"axis {want!r} is {seen[0]} in {seen[1]!r} but {n} in {spec.name!r}")
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise GraphIOError(self.path, f"input {spec.name!r} holds NaN or inf")
            out[spec.name] = a
        return out

    def run(self, **feeds: np.ndarray) -> dict[str, np.ndarray]:
        """Run the graph on checked feeds → {output name: array}."""
        checked = self.check_feeds(feeds)
        try:
            res = self.session.run(self._output_names, checked)
        except _ORT_ERRORS as e:
            first = (str(e).strip().splitlines() or [type(e).__name__])[0]
            raise GraphIOError(self.path, f"ONNX Runtime failed: {first[:300]}") from None
        return dict(zip(self._output_names, res))
