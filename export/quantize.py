"""Weight-only int8 quantisation of an ONNX graph (the shipped prompt encoders, DESIGN §8).

Every large float weight (an initializer of at least :data:`MIN_ELEMENTS` values with two or
more axes) is stored as int8 with one float32 scale per output channel, symmetric
(zero point 0):

    scale[c] = max |W[c]| / 127      (1.0 where the channel is all zeros)
    W_q      = round(W / scale)      in [-127, 127], int8

and the graph computes ``W ≈ DequantizeLinear(W_q, scale, 0, axis)`` before its first use.
The channel axis is the one a consumer reads per output: 0 for ``Conv`` weights and
``Gather`` tables (rows), the last axis for ``MatMul`` / ``Gemm`` right-hand sides. So the
file is ~4× smaller while activations stay float32: only ai.onnx ``DequantizeLinear``
(opset ≥ 13 for ``axis``) is added, which every engine that runs ONNX supports, unlike the
integer kernels (``MatMulInteger``, ``DynamicQuantizeLinear``) of dynamic quantisation.

The result depends only on the input graph's bytes (numpy's round-half-to-even on float32),
so the same fp32 export always gives the same int8 file.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import helper, numpy_helper

#: initializers with fewer values (biases, norms, small tables) stay float32
MIN_ELEMENTS = 4096
QMAX = 127


def quantize_weights(model: onnx.ModelProto, min_elements: int = MIN_ELEMENTS) -> tuple[onnx.ModelProto, dict]:
    """A copy of ``model`` with its large float weights stored as int8 (module docstring).

    Returns:
        (the quantised model, a report: ``{"weights": n, "int8_values": n, "float_values": n,
        "max_rel_error": e}``, where e is the largest per-weight ``max|W − Ŵ| / max|W|``).
    """
    m = onnx.ModelProto()
    m.CopyFrom(model)
    g = m.graph
    consumers: dict[str, list[tuple[onnx.NodeProto, int]]] = {}
    for n in g.node:
        for i, name in enumerate(n.input):
            consumers.setdefault(name, []).append((n, i))
    keep, new_inits, new_nodes = [], [], []
    n_weights = int8_values = float_values = 0
    max_rel = 0.0
    for init in g.initializer:
        w = numpy_helper.to_array(init)
        uses = consumers.get(init.name, [])
        axis = _channel_axis(w, uses)
        if w.dtype != np.float32 or w.ndim < 2 or w.size < min_elements or axis is None:
            keep.append(init)
            float_values += int(w.size)
            continue
        red = tuple(a for a in range(w.ndim) if a != axis)
        amax = np.max(np.abs(w), axis=red)  # (channels,)
        scale = np.where(amax > 0, amax / np.float32(QMAX), np.float32(1.0)).astype(np.float32)
        shape = [1] * w.ndim
        shape[axis] = -1
        q = np.clip(np.round(w / scale.reshape(shape)), -QMAX, QMAX).astype(np.int8)
        err = float(np.max(np.abs(q.astype(np.float32) * scale.reshape(shape) - w)))
        max_rel = max(max_rel, err / max(float(np.max(np.abs(w))), 1e-30))
        qname, sname, zname = f"{init.name}__q", f"{init.name}__scale", f"{init.name}__zero"
        new_inits += [numpy_helper.from_array(q, qname), numpy_helper.from_array(scale, sname),
                      numpy_helper.from_array(np.zeros(scale.shape, np.int8), zname)]
        new_nodes.append(helper.make_node("DequantizeLinear", [qname, sname, zname], [init.name],
                                          name=f"dequantize_{init.name}", axis=axis))
        n_weights += 1
        int8_values += int(w.size)
    del g.initializer[:]
    g.initializer.extend(keep + new_inits)
    nodes = list(g.node)
    del g.node[:]
    g.node.extend(new_nodes + nodes)  # dequantisation first: the graph stays topologically sorted
    for vi in list(g.input):  # an initializer that was also listed as a graph input
        if any(vi.name == n.output[0] for n in new_nodes):
            g.input.remove(vi)
    if not any(o.domain in ("", "ai.onnx") and o.version >= 13 for o in m.opset_import):
        raise ValueError("per-channel DequantizeLinear needs ai.onnx opset >= 13")
    onnx.checker.check_model(m, full_check=True)
    return m, {"weights": n_weights, "int8_values": int8_values, "float_values": float_values,
               "max_rel_error": max_rel}


def _channel_axis(w: np.ndarray, uses: list[tuple[onnx.NodeProto, int]]) -> int | None:
    """The per-output-channel axis of a weight from how it is used, or None (not a weight
    we know how to quantise: used by several kinds of node, or by none)."""
    axes = set()
    for node, slot in uses:
        if node.op_type == "Conv" and slot == 1:
            axes.add(0)
        elif node.op_type == "Gather" and slot == 0:
            axis = next((a.i for a in node.attribute if a.name == "axis"), 0)
            axes.add(0 if axis == 0 else None)
        elif node.op_type == "MatMul" and slot == 1:
            axes.add(w.ndim - 1)
        elif node.op_type == "Gemm" and slot == 1:
            trans_b = next((a.i for a in node.attribute if a.name == "transB"), 0)
            axes.add(0 if trans_b else 1)
        else:
            axes.add(None)
    if len(axes) != 1:
        return None
    return axes.pop()
