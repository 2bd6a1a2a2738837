"""The ONNX rules every graph we ship must pass (DESIGN §8), and the checker that
enforces them.

A shipped graph is plain fp32 ONNX that any engine can run, not only ONNX Runtime:

- exported with ``torch.onnx.export(..., dynamo=True, opset_version=18,
  external_data=False)`` (see :func:`prepare_model` for what to do with its output);
- IR version 8 (torch 2.13's exporter writes IR 10; opset 18 needs only IR 8, and
  :func:`set_ir_version` downgrades it, dropping the IR-10-only metadata fields);
- ``onnx.checker.check_model(full_check=True)`` passes;
- only the default domain (``""`` / ``"ai.onnx"``), opset <= 18, and only operators from
  :data:`SAFE_OPS` -- no control flow (Loop, If, Scan), no Einsum, no scatters, no fused
  ops of newer opsets (Attention, Gelu-20, GroupNormalization, RMSNormalization), nothing
  from ``com.microsoft`` or any other domain;
- no local functions (:func:`prepare_model` inlines them);
- every tensor of rank <= 8 after shape inference;
- float32 graph inputs and outputs (int64 only for inputs named in ``int_inputs``, e.g.
  token ids and attention masks), and only float32 / int64 / int32 / bool inside;
- weights embedded (no external data).

:func:`check_model` collects every violation and raises one :class:`UnsafeGraphError`
listing them (each with a short ``code``), or returns a :class:`GraphReport`.
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Collection, Iterator

import onnx
import onnx.inliner
from google.protobuf.message import DecodeError
from onnx import TensorProto

from motions_runtime.errors import FormatError, MotionsError

log = logging.getLogger(__name__)

#: ai.onnx operators our graphs may use. Chosen from what our exports emit (transformer
#: blocks, convolutions, the BERT text encoder, EfficientNet-Lite) and what the common
#: engines (ONNX Runtime, TensorRT, Unity Sentis, ORT-web, CoreML converters) all run:
#: elementwise math, matrix products, normalisation and reductions, convolution and
#: pooling, static-rank shape manipulation, comparisons and ``Where``. ``Trilu`` (causal
#: masks) and ``Range`` (position indices) are in; data-dependent-shape ops (NonZero,
#: Unique, TopK, Resize) and everything in :data:`FORBIDDEN_OPS` are out.
SAFE_OPS: frozenset[str] = frozenset({
    # elementwise math
    "Abs", "Add", "Ceil", "Clip", "Cos", "Div", "Erf", "Exp", "Floor", "Log", "Max", "Min",
    "Mul", "Neg", "Pow", "Reciprocal", "Round", "Sign", "Sin", "Sqrt", "Sub",
    # activations
    "Relu", "LeakyRelu", "Sigmoid", "HardSigmoid", "Softplus", "Tanh", "Softmax", "LogSoftmax",
    # products, normalisation, convolution, pooling
    "MatMul", "Gemm", "LayerNormalization", "BatchNormalization", "Conv", "Pad",
    "AveragePool", "GlobalAveragePool", "MaxPool",
    # reductions
    "ReduceMean", "ReduceSum", "ReduceMax", "ReduceMin", "ReduceL2",
    # comparisons and logic
    "Equal", "Less", "LessOrEqual", "Greater", "GreaterOrEqual", "And", "Or", "Not", "Where",
    # shapes, indexing, types
    "Cast", "Concat", "Constant", "ConstantOfShape", "Expand", "Flatten", "Gather",
    "GatherElements", "Identity", "Range", "Reshape", "Shape", "Size", "Slice", "Split",
    "Squeeze", "Tile", "Transpose", "Trilu", "Unsqueeze",
})

#: What weight-only int8 graphs add (the shipped prompt encoders, ``motions_export.quantize``):
#: int8 initializers turned into float32 before use; no integer arithmetic.
WEIGHT_QUANT_OPS: frozenset[str] = frozenset({"DequantizeLinear"})

#: Operators DESIGN §8 names as forbidden (they are not in SAFE_OPS either; this set only
#: gives a sharper message).
FORBIDDEN_OPS: frozenset[str] = frozenset({
    "Loop", "If", "Scan", "Einsum", "ScatterND", "ScatterElements", "Scatter", "Attention",
    "Gelu", "GroupNormalization", "RMSNormalization",
})

DEFAULT_DOMAINS = ("", "ai.onnx")

#: Element types allowed anywhere inside a graph (DESIGN §8: unoptimised fp32 graphs).
DEFAULT_TENSOR_TYPES: frozenset[int] = frozenset({TensorProto.FLOAT, TensorProto.INT64, TensorProto.INT32, TensorProto.BOOL})


@dataclass(frozen=True)
class GraphProblem:
    """One rule a graph breaks: ``code`` is one of checker, ir_version, opset, domain,
    op, local_functions, io_dtype, dtype, rank, dynamic_dim, shape_inference,
    external_data."""

    code: str
    message: str

    def __str__(self) -> str:
        return f"[{self.code}] {self.message}"


class UnsafeGraphError(MotionsError):
    """A graph breaks the ONNX rules of DESIGN §8; ``problems`` lists every violation."""

    def __init__(self, problems: list[GraphProblem], path: str | os.PathLike | None = None):
        self.problems = tuple(problems)
        self.path = None if path is None else os.fspath(path)
        head = f"{self.path}: " if self.path else ""
        lines = "\n  ".join(str(p) for p in self.problems[:30])
        more = f"\n  ... and {len(self.problems) - 30} more" if len(self.problems) > 30 else ""
        super().__init__(f"{head}ONNX graph breaks {len(self.problems)} rule(s) (DESIGN §8):\n  {lines}{more}")

    @property
    def codes(self) -> set[str]:
        return {p.code for p in self.problems}


@dataclass(frozen=True)
class TensorInfo:
    """A graph input or output: name, element type (numpy name, e.g. ``float32``) and
    shape, whose entries are ints, dynamic dimension names (str) or None (unknown)."""

    name: str
    dtype: str
    shape: tuple[int | str | None, ...] | None

    def to_dict(self) -> dict:
        return {"name": self.name, "dtype": self.dtype, "shape": None if self.shape is None else list(self.shape)}


@dataclass(frozen=True)
class GraphReport:
    """What :func:`check_model` found in a graph that passed.

    Attributes:
        ir_version, opset: the model's IR version and default-domain opset.
        op_histogram: node count per operator (subgraphs and functions included).
        inputs, outputs: :class:`TensorInfo` of the graph inputs and outputs.
        dynamic_dims: the names of the dynamic dimensions of inputs and outputs.
        max_rank: the largest tensor rank after shape inference.
        unknown_shapes: tensors whose shape inference could not find (a count).
        num_nodes, num_parameters: node count and weight element count.
        local_functions: names of the local functions that were inlined for the check.
        producer: producer name and version.
    """

    ir_version: int
    opset: int
    op_histogram: dict[str, int]
    inputs: tuple[TensorInfo, ...]
    outputs: tuple[TensorInfo, ...]
    dynamic_dims: tuple[str, ...]
    max_rank: int
    unknown_shapes: int
    num_nodes: int
    num_parameters: int
    local_functions: tuple[str, ...] = field(default=())
    producer: str = ""

    def to_dict(self) -> dict:
        """JSON-safe (for the export report and the manifest)."""
        return {
            "ir_version": self.ir_version, "opset": self.opset, "op_histogram": dict(self.op_histogram),
            "inputs": [t.to_dict() for t in self.inputs], "outputs": [t.to_dict() for t in self.outputs],
            "dynamic_dims": list(self.dynamic_dims), "max_rank": self.max_rank,
            "unknown_shapes": self.unknown_shapes, "num_nodes": self.num_nodes,
            "num_parameters": self.num_parameters, "local_functions": list(self.local_functions),
            "producer": self.producer,
        }


# --------------------------------------------------------------------------- helpers
def load_model(model: onnx.ModelProto | str | os.PathLike) -> tuple[onnx.ModelProto, str | None]:
    """A ModelProto and its path (None when given a proto). Raises ``FormatError``."""
    if isinstance(model, onnx.ModelProto):
        return model, None
    path = Path(model)
    try:
        return onnx.load(os.fspath(path), load_external_data=False), os.fspath(path)
    except OSError as e:
        raise FormatError(path, f"cannot read ONNX model: {e.strerror or e}") from None
    except (DecodeError, ValueError) as e:  # not an ONNX file
        raise FormatError(path, f"not a readable ONNX model ({type(e).__name__}: {e})") from None


def _dtype_name(elem_type: int) -> str:
    try:
        return str(onnx.helper.tensor_dtype_to_np_dtype(elem_type))
    except (KeyError, ValueError, TypeError):
        return TensorProto.DataType.Name(elem_type).lower() if elem_type in TensorProto.DataType.values() else str(elem_type)


def _shape(vi: onnx.ValueInfoProto) -> tuple[int | str | None, ...] | None:
    tt = vi.type.tensor_type
    if not tt.HasField("shape"):
        return None
    out: list[int | str | None] = []
    for d in tt.shape.dim:
        if d.HasField("dim_value"):
            out.append(int(d.dim_value))
        elif d.HasField("dim_param"):
            out.append(d.dim_param)
        else:
            out.append(None)
    return tuple(out)


def _graphs(graph: onnx.GraphProto) -> Iterator[onnx.GraphProto]:
    """The graph and, recursively, every subgraph in node attributes (If/Loop/Scan)."""
    yield graph
    for node in graph.node:
        for a in node.attribute:
            if a.type == onnx.AttributeProto.GRAPH:
                yield from _graphs(a.g)
            elif a.type == onnx.AttributeProto.GRAPHS:
                for g in a.graphs:
                    yield from _graphs(g)


def _strip_ir10_metadata(model: onnx.ModelProto) -> None:
    """Clear the ``metadata_props`` of graphs, nodes, values, tensors and functions (IR 10
    fields; the model-level ``metadata_props`` is older and kept)."""
    def graph(g: onnx.GraphProto) -> None:
        for sub in _graphs(g):
            del sub.metadata_props[:]
            for n in sub.node:
                del n.metadata_props[:]
            for vi in list(sub.input) + list(sub.output) + list(sub.value_info):
                del vi.metadata_props[:]
            for t in sub.initializer:
                del t.metadata_props[:]

    graph(model.graph)
    for fn in model.functions:
        del fn.metadata_props[:]
        for n in fn.node:
            del n.metadata_props[:]
        for vi in fn.value_info:
            del vi.metadata_props[:]


def set_ir_version(model: onnx.ModelProto, ir_version: int = 8) -> onnx.ModelProto:
    """A copy of ``model`` declared as ``ir_version``.

    torch 2.13's dynamo exporter writes IR 10 although opset 18 needs only IR 8. Below IR
    10 the node/graph/value/tensor ``metadata_props`` (IR-10 fields the exporter fills with
    torch provenance) are removed, so the file holds nothing an IR-8 reader lacks.

    Raises:
        UnsafeGraphError: the model's opsets need a newer IR version.
    """
    out = onnx.ModelProto()
    out.CopyFrom(model)
    need = onnx.helper.find_min_ir_version_for(list(out.opset_import), ignore_unknown=True)
    if need > ir_version:
        raise UnsafeGraphError([GraphProblem("ir_version", f"the model's opsets need IR version >= {need}, cannot declare {ir_version}")])
    out.ir_version = int(ir_version)
    if ir_version < 10:
        _strip_ir10_metadata(out)
    return out


def inline_functions(model: onnx.ModelProto) -> onnx.ModelProto:
    """A copy with every local function inlined (``onnx.inliner``) and the opset imports
    that only those functions used removed."""
    if not model.functions:
        return model
    out = onnx.inliner.inline_local_functions(model)
    used = {n.domain for g in _graphs(out.graph) for n in g.node} | {""}
    keep = [o for o in out.opset_import if o.domain in used or o.domain in DEFAULT_DOMAINS]
    del out.opset_import[:]
    out.opset_import.extend(keep)
    return out


def prepare_model(model: onnx.ModelProto, ir_version: int = 8) -> onnx.ModelProto:
    """What to do with a fresh ``torch.onnx.export(...).model_proto`` before
    :func:`check_model` and saving: inline local functions, then declare ``ir_version``."""
    return set_ir_version(inline_functions(model), ir_version)


# --------------------------------------------------------------------------- the check
def check_model(
    model: onnx.ModelProto | str | os.PathLike,
    *,
    max_opset: int = 18,
    max_rank: int = 8,
    ir_version: int = 8,
    int_inputs: Collection[str] = (),
    dynamic_dims: Collection[str] | None = None,
    tensor_types: Collection[int] = DEFAULT_TENSOR_TYPES,
    allow_local_functions: bool = False,
    extra_ops: Collection[str] = (),
) -> GraphReport:
    """Check a model against the ONNX rules (module docstring, DESIGN §8).

    Long on purpose: one pass over the graph that applies the rules in the order the
    module docstring lists them, each a few lines that add to one report; the arguments'
    documentation is a third of it.

    Args:
        model: a ModelProto or the path of a ``.onnx`` file (never modified).
        max_opset: the highest default-domain opset allowed.
        max_rank: the highest tensor rank allowed (after shape inference).
        ir_version: the IR version the model must declare.
        int_inputs: names of graph inputs that must be int64 (token ids, attention masks);
            every other input and every output must be float32.
        dynamic_dims: if given, the only dynamic dimension names inputs and outputs may use
            (e.g. ``{"batch", "frames"}``); a dynamic dimension without a name is then a
            violation too.
        tensor_types: ``TensorProto`` element types allowed inside the graph.
        allow_local_functions: accept a model with local functions (they are inlined for
            the check either way; a shipped graph should not have them).
        extra_ops: ai.onnx operators allowed on top of :data:`SAFE_OPS` (the shipped
            encoders add :data:`WEIGHT_QUANT_OPS`).

    Returns:
        a :class:`GraphReport`.

    Raises:
        UnsafeGraphError: listing every violation (``.problems``, ``.codes``).
        FormatError: the file cannot be read.
    """
    model, path = load_model(model)
    problems: list[GraphProblem] = []

    def bad(code: str, message: str) -> None:
        problems.append(GraphProblem(code, message))

    # --- IR version and opsets
    if model.ir_version != ir_version:
        hint = " (call motions_export.onnx_rules.set_ir_version after export)" if model.ir_version > ir_version else ""
        bad("ir_version", f"IR version is {model.ir_version}, expected {ir_version}{hint}")
    fn_domains = {f.domain for f in model.functions}
    opset = -1
    for o in model.opset_import:
        if o.domain in DEFAULT_DOMAINS:
            opset = max(opset, int(o.version))
            if o.version > max_opset:
                bad("opset", f"default-domain opset {o.version} > {max_opset}")
        elif o.domain not in fn_domains:
            bad("domain", f"imports operator domain {o.domain!r} (version {o.version}); only ai.onnx is allowed")
    if opset < 0:
        bad("opset", "no default-domain (ai.onnx) opset import")

    # --- nodes, in the graph, its subgraphs and local functions
    fn_keys = {(f.domain, f.name) for f in model.functions}
    fn_names = tuple(sorted(f"{f.domain}::{f.name}" if f.domain else f.name for f in model.functions))
    if model.functions and not allow_local_functions:
        bad("local_functions", f"has {len(model.functions)} local function(s) {list(fn_names)[:5]}; inline them (prepare_model)")
    node_lists = [g.node for g in _graphs(model.graph)]
    for f in model.functions:
        node_lists.append(f.node)
        for n in f.node:  # subgraphs inside function bodies
            for a in n.attribute:
                if a.type == onnx.AttributeProto.GRAPH:
                    node_lists.extend(g.node for g in _graphs(a.g))
    hist: Counter[str] = Counter()
    seen_bad: set[str] = set()
    for nodes in node_lists:
        for n in nodes:
            if (n.domain, n.op_type) in fn_keys:
                continue  # a call of a local function, whose body is walked itself
            key = n.op_type if n.domain in DEFAULT_DOMAINS else f"{n.domain}::{n.op_type}"
            hist[key] += 1
            if key in seen_bad:
                continue
            if n.domain not in DEFAULT_DOMAINS:
                seen_bad.add(key)
                bad("domain", f"node {n.name or n.output[0]!r} uses {key} (domain {n.domain!r}); only ai.onnx is allowed")
            elif n.op_type in FORBIDDEN_OPS:
                seen_bad.add(key)
                bad("op", f"{n.op_type} is forbidden (DESIGN §8), e.g. node {n.name or n.output[0]!r}")
            elif n.op_type not in SAFE_OPS and n.op_type not in extra_ops:
                seen_bad.add(key)
                bad("op", f"{n.op_type} is not on the safe-op list, e.g. node {n.name or n.output[0]!r}")

    # --- weights must be embedded
    for t in model.graph.initializer:
        if t.data_location == TensorProto.EXTERNAL:
            bad("external_data", f"initializer {t.name!r} is stored as external data; export with external_data=False")
            break

    # --- onnx's own full check (includes strict shape inference)
    try:
        onnx.checker.check_model(model, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as e:
        bad("checker", f"onnx.checker failed: {str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}")

    # --- shapes and types after shape inference (on the inlined model)
    flat = model
    if model.functions:
        try:
            flat = inline_functions(model)
        except (RuntimeError, ValueError) as e:  # the C++ inliner's errors
            bad("local_functions", f"cannot inline local functions: {e}")
    try:
        inferred = onnx.shape_inference.infer_shapes(flat, check_type=True, strict_mode=True, data_prop=True)
    except (onnx.shape_inference.InferenceError, onnx.checker.ValidationError) as e:
        bad("shape_inference", f"shape inference failed: {str(e).strip().splitlines()[0] if str(e).strip() else e}")
        inferred = flat
    g = inferred.graph
    init_names = {t.name for t in g.initializer}
    values: list[tuple[str, int, int | None]] = []  # (name, elem_type, rank or None)
    for sub in _graphs(g):
        for vi in list(sub.input) + list(sub.output) + list(sub.value_info):
            if vi.type.HasField("tensor_type"):
                sh = _shape(vi)
                values.append((vi.name, vi.type.tensor_type.elem_type, None if sh is None else len(sh)))
        for t in sub.initializer:
            values.append((t.name, t.data_type, len(t.dims)))
        for n in sub.node:
            if n.op_type == "Constant" and n.domain in DEFAULT_DOMAINS:
                for a in n.attribute:
                    if a.type == onnx.AttributeProto.TENSOR:
                        values.append((n.output[0], a.t.data_type, len(a.t.dims)))
    allowed_types = set(tensor_types)
    known = {name for name, _, rank in values if rank is not None}
    produced = {o for sub in _graphs(g) for n in sub.node for o in n.output if o}
    unknown = len(produced - known)
    top_rank = 0
    seen: set[tuple[str, str]] = set()
    for name, et, rank in values:
        if rank is not None:
            top_rank = max(top_rank, rank)
            if rank > max_rank and ("rank", name) not in seen:
                seen.add(("rank", name))
                bad("rank", f"tensor {name!r} has rank {rank} > {max_rank}")
        if et and et not in allowed_types and ("dtype", name) not in seen:
            seen.add(("dtype", name))
            bad("dtype", f"tensor {name!r} is {_dtype_name(et)}; allowed: {sorted(_dtype_name(t) for t in allowed_types)}")

    # --- graph inputs and outputs
    int_inputs = set(int_inputs)
    inputs = [vi for vi in g.input if vi.name not in init_names]
    in_names = {vi.name for vi in inputs}
    for name in sorted(int_inputs - in_names):
        bad("io_dtype", f"int_inputs names {name!r}, which is not a graph input (inputs: {sorted(in_names)})")

    def info(vi: onnx.ValueInfoProto) -> TensorInfo:
        return TensorInfo(vi.name, _dtype_name(vi.type.tensor_type.elem_type), _shape(vi))

    ins, outs = tuple(info(v) for v in inputs), tuple(info(v) for v in g.output)
    for t in ins:
        want = "int64" if t.name in int_inputs else "float32"
        if t.dtype != want:
            bad("io_dtype", f"input {t.name!r} is {t.dtype}, expected {want}")
    for t in outs:
        if t.dtype != "float32":
            bad("io_dtype", f"output {t.name!r} is {t.dtype}, expected float32")
    dyn: list[str] = []
    for t in ins + outs:
        for d in t.shape or ():
            if isinstance(d, str) and d not in dyn:
                dyn.append(d)
            if dynamic_dims is not None and (d is None or (isinstance(d, str) and d not in dynamic_dims)):
                bad("dynamic_dim", f"{t.name!r} has dynamic dimension {d!r} in shape {t.shape}; allowed: {sorted(dynamic_dims)}")
        if dynamic_dims is not None and t.shape is None:
            bad("dynamic_dim", f"{t.name!r} has no shape")

    if problems:
        raise UnsafeGraphError(problems, path)
    report = GraphReport(
        ir_version=int(model.ir_version),
        opset=opset,
        op_histogram=dict(sorted(hist.items())),
        inputs=ins,
        outputs=outs,
        dynamic_dims=tuple(dyn),
        max_rank=top_rank,
        unknown_shapes=unknown,
        num_nodes=sum(hist.values()),
        num_parameters=int(sum(_numel(t) for t in model.graph.initializer)),
        local_functions=fn_names,
        producer=f"{model.producer_name} {model.producer_version}".strip(),
    )
    log.info("ONNX check passed%s: %d nodes, ops %s", f" ({path})" if path else "", report.num_nodes, report.op_histogram)
    return report


def _numel(t: TensorProto) -> int:
    n = 1
    for d in t.dims:
        n *= int(d)
    return n
