"""What a glTF document may hold: the component and element types of accessors, and one
declarative check of the JSON properties this package reads or copies (``_check_schema``).

Part of ``motions_runtime.formats.gltf`` (see the package docstring); the container parser
(``container._load``) runs the check before anything else reads the document.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motions_runtime import limits
from motions_runtime.errors import FormatError

_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# ------------------------------------------------------------------------- schema
# One declarative check of the glTF JSON properties this module reads or copies (glTF 2.0
# schema, types and ranges), so that type confusion ("children": 7, "buffers": [1],
# "byteLength": "abc", negative offsets) is one FormatError naming the property instead of a
# TypeError deep inside a reader. Unknown properties are left to the writer (not copied).
_UINT, _NUM, _STR, _BOOL, _OBJ = "uint", "number", "string", "bool", "object"


def _idx(target: str) -> tuple[str, str]:
    return ("index", target)


def _idx_list(target: str) -> tuple[str, str]:
    return ("index list", target)


def _nums(n: int) -> tuple[str, int]:
    return ("numbers", n)


_SPARSE = {"count": _UINT, "indices": {"bufferView": _idx("bufferViews"), "byteOffset": _UINT,
                                        "componentType": ("enum", tuple(_DTYPES))},
           "values": {"bufferView": _idx("bufferViews"), "byteOffset": _UINT}}
_GLTF_SCHEMA: dict[str, dict] = {
    "accessors": {"bufferView": _idx("bufferViews"), "byteOffset": _UINT, "componentType": ("enum", tuple(_DTYPES)),
                  "normalized": _BOOL, "count": _UINT, "type": ("enum", tuple(_NCOMP)), "name": _STR,
                  "min": _nums(-16), "max": _nums(-16), "sparse": _SPARSE},
    "animations": {"name": _STR,
                   "channels": ("list", {"sampler": _UINT, "target": {"node": _idx("nodes"), "path": _STR}}),
                   "samplers": ("list", {"input": _idx("accessors"), "output": _idx("accessors"),
                                         "interpolation": ("enum", ("LINEAR", "STEP", "CUBICSPLINE"))})},
    "buffers": {"byteLength": _UINT, "uri": _STR, "name": _STR},
    "bufferViews": {"buffer": _idx("buffers"), "byteOffset": _UINT, "byteLength": _UINT,
                    "byteStride": ("range", (4, 252)), "target": _UINT, "name": _STR},
    "images": {"uri": _STR, "bufferView": _idx("bufferViews"), "mimeType": _STR, "name": _STR},
    "materials": {"name": _STR},
    "meshes": {"name": _STR, "primitives": ("list", {"attributes": ("index map", "accessors"),
                                                     "indices": _idx("accessors"), "material": _idx("materials"),
                                                     "mode": _UINT})},
    "nodes": {"name": _STR, "children": _idx_list("nodes"), "mesh": _idx("meshes"), "skin": _idx("skins"),
              "camera": _idx("cameras"), "translation": _nums(3), "rotation": _nums(4), "scale": _nums(3),
              "matrix": _nums(16)},
    "samplers": {"name": _STR},
    "scenes": {"name": _STR, "nodes": _idx_list("nodes")},
    "skins": {"name": _STR, "joints": _idx_list("nodes"), "skeleton": _idx("nodes"),
              "inverseBindMatrices": _idx("accessors")},
    "textures": {"name": _STR, "source": _idx("images"), "sampler": _idx("samplers")},
    "cameras": {"name": _STR},
}
_REQUIRED = {"accessors": ("componentType", "count", "type"), "bufferViews": ("byteLength",),
             "buffers": ("byteLength",), "animations": ("channels", "samplers"), "meshes": ("primitives",),
             "skins": ("joints",)}


def _is_int(v) -> bool:
    return type(v) is int  # bool is not an index


def _check_schema(p: Path, doc: dict) -> None:
    """Raise ``FormatError`` naming the first property of ``doc`` whose type or range is
    wrong (see ``_GLTF_SCHEMA``), or a document nested deeper than ``MAX_JSON_DEPTH``."""
    if not limits.json_depth_ok(doc):
        raise FormatError(p, f"glTF JSON nests deeper than {limits.MAX_JSON_DEPTH} levels")
    sizes = {k: len(doc[k]) if isinstance(doc.get(k), list) else 0 for k in _GLTF_SCHEMA}
    if "scene" in doc:
        _check_value(p, sizes, "scene", ("index", "scenes"), doc["scene"])
    for key, spec in _GLTF_SCHEMA.items():
        if key not in doc:
            continue
        items = doc[key]
        if not isinstance(items, list):
            raise _bad(p, f"'{key}'", "a list", items)
        for i, item in enumerate(items):
            _check_value(p, sizes, f"{key}[{i}]", spec, item)
            for r in _REQUIRED.get(key, ()):
                if r not in item:
                    raise FormatError(p, f"{key}[{i}] has no '{r}'")
    _check_parts(p, doc)


def _bad(p: Path, where: str, want: str, v) -> FormatError:
    shown = repr(v)
    return FormatError(p, f"{where} must be {want}, got {shown[:60]}")


def _check_value(p: Path, sizes: dict[str, int], where: str, spec, v) -> None:
    """Raise ``FormatError`` if the value ``v`` at ``where`` does not fit ``spec`` (one entry
    of ``_GLTF_SCHEMA``); ``sizes`` is the length of each top-level list (index ranges)."""
    if isinstance(spec, dict):
        if not isinstance(v, dict):
            raise _bad(p, where, "an object", v)
        for k, sub in spec.items():
            if k in v:
                _check_value(p, sizes, f"{where}.{k}", sub, v[k])
        return
    if spec == _UINT:
        if not (_is_int(v) and v >= 0):
            raise _bad(p, where, "an integer >= 0", v)
    elif spec == _STR:
        if not isinstance(v, str):
            raise _bad(p, where, "a string", v)
    elif spec == _BOOL:
        if not isinstance(v, bool):
            raise _bad(p, where, "true or false", v)
    elif spec[0] == "enum":
        if v not in spec[1] or isinstance(v, bool):
            raise _bad(p, where, f"one of {list(spec[1])}", v)
    elif spec[0] == "range":
        lo, hi = spec[1]
        if not (_is_int(v) and lo <= v <= hi):
            raise _bad(p, where, f"an integer in {lo}..{hi}", v)
    elif spec[0] == "index":
        if not (_is_int(v) and 0 <= v < sizes[spec[1]]):
            raise _bad(p, where, f"an index into '{spec[1]}' (0..{sizes[spec[1]] - 1})", v)
    elif spec[0] == "index list":
        if not isinstance(v, list):
            raise _bad(p, where, f"a list of indices into '{spec[1]}'", v)
        for i, x in enumerate(v):
            _check_value(p, sizes, f"{where}[{i}]", ("index", spec[1]), x)
    elif spec[0] == "index map":
        if not isinstance(v, dict):
            raise _bad(p, where, f"an object of indices into '{spec[1]}'", v)
        for k, x in v.items():
            _check_value(p, sizes, f"{where}.{k}", ("index", spec[1]), x)
    elif spec[0] == "numbers":
        n = spec[1]
        if not (isinstance(v, list) and (len(v) == n if n > 0 else 1 <= len(v) <= -n)
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)):
            raise _bad(p, where, f"a list of {n if n > 0 else f'1..{-n}'} finite numbers", v)
    elif spec[0] == "list":
        if not isinstance(v, list):
            raise _bad(p, where, "a list", v)
        for i, x in enumerate(v):
            _check_value(p, sizes, f"{where}[{i}]", spec[1], x)
    else:  # pragma: no cover
        raise AssertionError(spec)


def _check_parts(p: Path, doc: dict) -> None:
    """The checks across properties, on a document whose types ``_check_schema`` has checked:
    the accessor count limit, complete sparse blocks, channels and samplers with their parts."""
    for i, a in enumerate(doc.get("accessors") or []):
        if a["count"] > limits.MAX_ACCESSOR_ELEMENTS:
            raise FormatError(p, f"accessors[{i}].count {a['count']} is over the limit of "
                                 f"{limits.MAX_ACCESSOR_ELEMENTS}")
        sp = a.get("sparse")
        if sp is not None:
            for r in ("count", "indices", "values"):
                if r not in sp:
                    raise FormatError(p, f"accessors[{i}].sparse has no '{r}'")
            if "bufferView" not in sp["indices"] or "bufferView" not in sp["values"] or "componentType" not in sp["indices"]:
                raise FormatError(p, f"accessors[{i}].sparse indices/values need a bufferView (and indices a componentType)")
            if sp["count"] > a["count"]:
                raise FormatError(p, f"accessors[{i}].sparse.count {sp['count']} is over the accessor's count {a['count']}")
    for i, an in enumerate(doc.get("animations") or []):
        for j, c in enumerate(an["channels"]):
            if "sampler" not in c or "target" not in c or "path" not in c["target"]:
                raise FormatError(p, f"animations[{i}].channels[{j}] needs a sampler and a target with a path")
        for j, smp in enumerate(an["samplers"]):
            if "input" not in smp or "output" not in smp:
                raise FormatError(p, f"animations[{i}].samplers[{j}] needs an input and an output accessor")
