"""glTF / GLB reading and animation writing (DESIGN §9) on the real sample characters and on
small hand-built files with known answers."""

from __future__ import annotations

import base64
import functools
import hashlib
import json
import logging
import struct
from pathlib import Path

import numpy as np
import pytest

from conftest import SHARED_DATA, shared
from gltf_validator import validate_many
from motions_runtime import rotations as rot
from motions_runtime.errors import FormatError
from motions_runtime.formats.gltf import add_animations, read_gltf, read_skin_weights, renormalise_weights
from motions_runtime.motion import Motion
from motions_runtime.skeleton import Skeleton

WUSON = ("characters", "wuson", "Testwuson.glb")
MINETEST = ("characters", "minetest", "mt_character.glb")
BCN = ("characters", "bcn_epileptic", "BCN_Epileptic.glb")


@functools.lru_cache(maxsize=None)
def _read(path: Path):
    """Every sample file is read once per test session (the biped files are large)."""
    return read_gltf(path)


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ------------------------------------------------------------------ independent GLB parsing
def _glb(path: Path) -> tuple[dict, bytes]:
    data = Path(path).read_bytes()
    assert data[:4] == b"glTF"
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + n])
    m = struct.unpack_from("<I", data, 20 + n)[0]
    return doc, data[28 + n : 28 + n + m]


_SIZES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_NC = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _accessor_bytes(doc: dict, blob: bytes, i: int) -> bytes:
    a = doc["accessors"][i]
    v = doc["bufferViews"][a["bufferView"]]
    elem = _SIZES[a["componentType"]] * _NC[a["type"]]
    stride = v.get("byteStride", elem)
    start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
    return blob[start : start + stride * (a["count"] - 1) + elem]


def _floats(doc: dict, blob: bytes, i: int) -> np.ndarray:
    a = doc["accessors"][i]
    assert a["componentType"] == 5126 and "byteStride" not in doc["bufferViews"][a["bufferView"]]
    return np.frombuffer(_accessor_bytes(doc, blob, i), np.float32).reshape(a["count"], _NC[a["type"]])


# Values that glTF defines as defaults; pygltflib writes some of them explicitly.
_DEFAULTS = {"normalized": False, "byteOffset": 0, "mode": 4, "alphaMode": "OPAQUE", "doubleSided": False,
             "emissiveFactor": [0.0, 0.0, 0.0], "roughnessFactor": 1.0, "metallicFactor": 1.0,
             "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "interpolation": "LINEAR"}


def _canon(x):
    if isinstance(x, dict):
        return {k: _canon(v) for k, v in x.items()
                if not (k in _DEFAULTS and v == _DEFAULTS[k]) and v not in ({}, [], None)}
    if isinstance(x, list):
        return [_canon(v) for v in x]
    return x


def _referenced_accessors(doc: dict, n_anims: int) -> set[int]:
    out = set()
    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            out.update(p["attributes"].values())
            if "indices" in p:
                out.add(p["indices"])
    for s in doc.get("skins", []):
        if "inverseBindMatrices" in s:
            out.add(s["inverseBindMatrices"])
    for a in doc.get("animations", [])[:n_anims]:
        for s in a["samplers"]:
            out.update((s["input"], s["output"]))
    return out


def _weights_accessors(doc: dict) -> set[int]:
    return {v for m in doc.get("meshes", []) for p in m["primitives"]
            for k, v in p["attributes"].items() if k.startswith("WEIGHTS_")}


# ------------------------------------------------------------------ hand-built test files
def _write_glb(path: Path, doc: dict, blob: bytes) -> Path:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    path.write_bytes(b"glTF" + struct.pack("<II", 2, total) + struct.pack("<I", len(js)) + b"JSON" + js
                     + struct.pack("<I", len(blob)) + b"BIN\0" + blob)
    return path


class _Builder:
    def __init__(self):
        self.blob = bytearray()
        self.doc = {"asset": {"version": "2.0"}, "accessors": [], "bufferViews": [], "buffers": []}

    def add(self, arr, ctype: int, atype: str, minmax: bool = False) -> int:
        arr = np.ascontiguousarray(arr)
        self.blob += b"\0" * (-len(self.blob) % 4)
        self.doc["bufferViews"].append({"buffer": 0, "byteOffset": len(self.blob), "byteLength": arr.nbytes})
        self.blob += arr.tobytes()
        acc = {"bufferView": len(self.doc["bufferViews"]) - 1, "componentType": ctype,
               "count": int(arr.shape[0]), "type": atype}
        if minmax:
            acc["min"] = [float(v) for v in np.atleast_2d(arr.T).T.min(0)]
            acc["max"] = [float(v) for v in np.atleast_2d(arr.T).T.max(0)]
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def save(self, path: Path) -> Path:
        self.doc["buffers"] = [{"byteLength": len(self.blob)}]
        return _write_glb(path, self.doc, bytes(self.blob))


def _q(axis, deg) -> np.ndarray:
    return rot.axis_angle_q(np.asarray(axis, float), np.deg2rad(deg))


def _angle_about(q: np.ndarray, axis) -> np.ndarray:
    """Signed angle (deg) of rotations about a known axis."""
    a = rot.q_to_a(q)
    return np.rad2deg(a @ np.asarray(axis, float))


def _tiny_character(tmp_path: Path, *, skin: bool = True) -> Path:
    """Joints A (root), B (child of A), C (child of B, a ``matrix`` node), D (a second root),
    skin order B, A, D, C (not topological), under a non-joint node 'Top' at y = 1."""
    b = _Builder()
    f32, u8 = 5126, 5121
    mat_c = rot.trs_to_matrix(np.array([1.0, 0, 0]), _q([0, 0, 1], 90), np.ones(3))
    b.doc["nodes"] = [
        {"name": "Top", "translation": [0, 1, 0], "children": [3, 5]},
        {"name": "mesh", "mesh": 0, **({"skin": 0} if skin else {})},
        {"name": "B", "translation": [0, 1, 0], "children": [4]},
        {"name": "A", "children": [2]},
        {"name": "C", "matrix": [float(v) for v in mat_c.T.reshape(-1)]},
        {"name": "D", "translation": [2, 0, 0]},
    ]
    b.doc["scenes"] = [{"nodes": [0, 1]}]
    b.doc["scene"] = 0
    pos = b.add(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), f32, "VEC3", minmax=True)
    attrs = {"POSITION": pos}
    if skin:
        attrs["JOINTS_0"] = b.add(np.array([[0, 1, 0, 0]] * 3, np.uint8), u8, "VEC4")
        attrs["WEIGHTS_0"] = b.add(np.array([[0.25, 0.75, 0, 0]] * 3, np.float32), f32, "VEC4")
        ibm = b.add(np.tile(np.eye(4, dtype=np.float32).reshape(1, 16), (4, 1)), f32, "MAT4")
        b.doc["skins"] = [{"joints": [2, 3, 5, 4], "inverseBindMatrices": ibm}]
    b.doc["meshes"] = [{"primitives": [{"attributes": attrs}]}]

    def sampler(times, values, atype, interp="LINEAR"):
        i = b.add(np.asarray(times, np.float32), f32, "SCALAR", minmax=True)
        o = b.add(np.asarray(values, np.float32), f32, atype)
        return {"input": i, "output": o, "interpolation": interp}

    s0 = [
        sampler([0, 0.1, 0.35], [_q([0, 1, 0], d) for d in (0, 30, 80)], "VEC4"),            # A rot
        sampler([0, 0.35], [[0, 0, 0], [0.7, 0, 0]], "VEC3"),                                # A trans
        sampler([0, 0.2], [_q([1, 0, 0], 10), _q([1, 0, 0], 50)], "VEC4", "STEP"),           # B rot
        sampler([0.1], [_q([0, 0, 1], 45)], "VEC4"),                                          # D one key
        sampler([0, 0.35], [[2, 0, 0], [2, 5, 0]], "VEC3"),                                  # D trans
    ]
    ch0 = [(3, "rotation"), (3, "translation"), (2, "rotation"), (5, "rotation"), (5, "translation")]
    # cubic spline about Z 0 -> 90 deg with zero tangents; A translation from a sparse accessor
    cub = np.zeros((6, 4), np.float32)
    cub[1], cub[4] = _q([0, 0, 1], 0), _q([0, 0, 1], 90)
    s1 = [sampler([0, 1], cub, "VEC4", "CUBICSPLINE")]
    t_in = b.add(np.array([0, 1], np.float32), f32, "SCALAR", minmax=True)
    sp_i = b.add(np.array([1], np.uint8), u8, "SCALAR")
    sp_v = b.add(np.array([[0, 0, 3]], np.float32), f32, "VEC3")
    b.doc["accessors"].append({"componentType": f32, "count": 2, "type": "VEC3", "sparse": {
        "count": 1, "indices": {"bufferView": b.doc["accessors"][sp_i]["bufferView"], "componentType": u8},
        "values": {"bufferView": b.doc["accessors"][sp_v]["bufferView"]}}})
    s1.append({"input": t_in, "output": len(b.doc["accessors"]) - 1, "interpolation": "LINEAR"})
    b.doc["animations"] = [
        {"name": "lin", "samplers": s0,
         "channels": [{"sampler": i, "target": {"node": n, "path": p}} for i, (n, p) in enumerate(ch0)]},
        {"samplers": s1, "channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}},
                                      {"sampler": 1, "target": {"node": 3, "path": "translation"}}]},
    ]
    return b.save(tmp_path / ("tiny.glb" if skin else "noskin.glb"))


# ================================================================== reading: known answers
def test_reader_known_answers(tmp_path, caplog):
    path = _tiny_character(tmp_path)
    with caplog.at_level(logging.WARNING, logger="motions_runtime.formats.gltf"):
        c = read_gltf(path, fps=20)
    sk = c.skeleton
    assert sk.names == ("A", "B", "C", "D")  # depth-first order: skin order was not topological
    assert sk.parents.tolist() == [-1, 0, 1, -1]
    assert c.joint_nodes == (3, 2, 4, 5)
    assert sk.roots == [0, 3]
    np.testing.assert_allclose(sk.base, rot.trs_to_matrix(np.array([0, 1.0, 0]), np.array([0, 0, 0, 1.0]), np.ones(3)))
    # C's rest comes from its matrix
    np.testing.assert_allclose(sk.offsets[2], [1, 0, 0], atol=1e-12)
    assert abs(abs(np.dot(sk.rest_rot[2], _q([0, 0, 1], 90))) - 1) < 1e-12
    assert c.mesh_vertex_count == 3 and not c.skin_weights_renormalised

    lin = c.animations["lin"]
    t = np.arange(8) / 20  # 0 .. 0.35 s
    assert lin.num_frames == 8 and lin.fps == 20
    want_a = np.interp(t, [0, 0.1, 0.35], [0, 30, 80])  # slerp about one axis = linear angle
    np.testing.assert_allclose(_angle_about(lin.local_rot[:, 0], [0, 1, 0]), want_a, atol=1e-4)
    np.testing.assert_allclose(lin.root_pos[:, 0], 2 * t, atol=1e-6)
    np.testing.assert_allclose(_angle_about(lin.local_rot[:, 1], [1, 0, 0]), np.where(t < 0.2 - 1e-9, 10, 50), atol=1e-4)
    np.testing.assert_allclose(_angle_about(lin.local_rot[:, 3], [0, 0, 1]), 45, atol=1e-4)  # one key holds
    np.testing.assert_allclose(lin.local_rot[:, 2], np.broadcast_to(sk.rest_rot[2], (8, 4)))   # no channel: rest
    # D, a second root, translates: an animated joint translation (Motion.translated)
    assert lin.translated == (3,)
    np.testing.assert_allclose(lin.joint_pos[:, 0], np.stack([np.full(8, 2.0), 5 * t / 0.35, np.zeros(8)], -1),
                               atol=1e-6)
    assert not any("translation" in r.getMessage() for r in caplog.records)

    cub = c.animations["animation_1"]  # unnamed animation
    assert cub.num_frames == 21
    ang = _angle_about(cub.local_rot[:, 1], [0, 0, 1])
    assert abs(ang[10] - 45) < 1e-4 and abs(ang[0]) < 1e-4 and abs(ang[20] - 90) < 1e-4
    assert np.all(np.diff(ang) > 0) and ang[2] < 0.5 * 9  # zero tangents ease in: under half of linear (9 deg)
    np.testing.assert_allclose(cub.root_pos[:, 2], 3 * np.arange(21) / 20, atol=1e-6)  # sparse output
    np.testing.assert_allclose(cub.local_rot[:, 0], np.broadcast_to(sk.rest_rot[0], (21, 4)))


def test_bad_files_raise_format_error(tmp_path):
    text = tmp_path / "notes.glb"
    text.write_text("this is not a model")
    with pytest.raises(FormatError, match="not a glTF"):
        read_gltf(text)
    trunc = tmp_path / "trunc.glb"
    trunc.write_bytes(b"glTF" + struct.pack("<II", 2, 4000) + b"\0" * 20)
    with pytest.raises(FormatError, match="trunc.glb"):
        read_gltf(trunc)
    noskin = _tiny_character(tmp_path, skin=False)
    with pytest.raises(FormatError, match="no skin") as e:
        read_gltf(noskin)
    assert "noskin.glb" in str(e.value)
    with pytest.raises(FormatError, match="no skin"):
        add_animations(noskin, tmp_path / "out.glb", [])
    with pytest.raises(FormatError, match="cannot read"):
        read_gltf(tmp_path / "missing.glb")


def test_gltf_json_with_external_and_embedded_buffers(tmp_path):
    glb = _tiny_character(tmp_path)
    doc, blob = _glb(glb)
    (tmp_path / "tiny data.bin").write_bytes(blob)
    ext = dict(doc, buffers=[{"uri": "tiny%20data.bin", "byteLength": len(blob)}])
    (tmp_path / "ext.gltf").write_text(json.dumps(ext))
    emb = dict(doc, buffers=[{"uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode(),
                              "byteLength": len(blob)}])
    (tmp_path / "emb.gltf").write_text(json.dumps(emb))
    ref = read_gltf(glb, fps=20)
    for name in ("ext.gltf", "emb.gltf"):
        c = read_gltf(tmp_path / name, fps=20)
        assert c.skeleton.names == ref.skeleton.names
        for k, m in ref.animations.items():
            np.testing.assert_array_equal(c.animations[k].local_rot, m.local_rot)
    m = ref.animations["lin"]
    out = add_animations(tmp_path / "ext.gltf", tmp_path / "from_gltf.glb", [m.replace(name="again")])
    back = read_gltf(out, fps=20)
    np.testing.assert_allclose(np.abs(np.sum(back.animations["again"].local_rot * m.local_rot, -1)), 1, atol=1e-6)
    np.testing.assert_array_equal(back.animations["lin"].local_rot, m.local_rot)
    # the matrix joint C is written as the same transform in TRS form (glTF cannot animate matrices)
    node_c = _glb(out)[0]["nodes"][4]
    assert "matrix" not in node_c
    np.testing.assert_allclose(rot.trs_to_matrix(np.array(node_c["translation"]), np.array(node_c["rotation"]),
                                                 np.array(node_c["scale"])),
                               np.array(doc["nodes"][4]["matrix"]).reshape(4, 4).T, atol=1e-7)
    r = validate_many([glb, out])
    assert r[0]["numErrors"] == 0 and r[1]["numErrors"] == 0, (r[0]["errors"], r[1]["errors"])  # sparse, no bufferView


# ================================================================== reading: sample data
def test_every_sample_glb_loads():
    files = sorted(SHARED_DATA.glob("**/*.glb"))
    if not files:
        pytest.skip(f"no sample data under {SHARED_DATA}")
    for f in files:
        c = _read(f)
        assert c.animations, f
        for m in c.animations.values():
            assert m.skeleton is c.skeleton
            assert np.allclose(np.linalg.norm(m.local_rot, axis=-1), 1.0)
        assert c.mesh_vertex_count > 0


def test_wuson():
    c = _read(shared(*WUSON))
    sk = c.skeleton
    assert len(sk) == 37
    assert {"Pelvis", "Spine_Back01", "Neck", "Mouth", "Ear_L", "ForeLeg_R_05", "HindLeg_L_04", "Tail06"} <= set(sk.names)
    assert len(sk.roots) == 2  # Spine_Back01 and Spine_Front01 under the non-joint 'Root' node
    assert sk.names[sk.parents[sk.index("Pelvis")]] == "Spine_Back03"
    assert c.fps == 30
    walk, run = c.animations["Wuson_Walk"], c.animations["Wuson_Run"]
    assert abs(walk.duration - 3.6) < 1 / 30 and abs(run.duration - 0.97) < 1 / 30
    assert c.animations["Wuson_Bind"].num_frames == 1
    assert c.skin_weights_renormalised
    # at frames that fall on keys, the sampled rotations are the file's key values
    doc, blob = _glb(shared(*WUSON))
    a = next(x for x in doc["animations"] if x["name"] == "Wuson_Walk")
    node_to_joint = {n: i for i, n in enumerate(c.joint_nodes)}
    checked = 0
    for ch in a["channels"]:
        if ch["target"]["path"] != "rotation" or ch["target"]["node"] not in node_to_joint:
            continue
        s = a["samplers"][ch["sampler"]]
        times, vals = _floats(doc, blob, s["input"])[:, 0], _floats(doc, blob, s["output"])
        frame = np.round(times * 30).astype(int)
        on = np.abs(frame / 30 - times) < 1e-5
        got = walk.local_rot[frame[on], node_to_joint[ch["target"]["node"]]]
        v = vals[on] / np.linalg.norm(vals[on], axis=1, keepdims=True)
        np.testing.assert_allclose(np.abs(np.sum(got * v, axis=1)), 1.0, atol=1e-6)
        checked += int(on.sum())
    assert checked > 1000


def test_bcn_and_minetest():
    bcn = _read(shared(*BCN))
    assert len(bcn.skeleton) == 54 and list(bcn.animations) == ["Epileptisch"]
    assert abs(bcn.animations["Epileptisch"].duration - 3.3) < 1 / 30
    mt = _read(shared(*MINETEST))
    assert mt.skeleton.names[0] == "Body"
    assert set(mt.skeleton.names) == {"Body", "Head", "Arm_Left", "Arm_Right", "Leg_Left", "Leg_Right"}
    assert mt.skeleton.parents.tolist() == [-1, 0, 0, 0, 0, 0]
    assert mt.fps == 60  # keys every 1/60 s
    assert mt.animations["anim"].num_frames == 222  # b3d frames 0..221 (keys start at frame 1)


def test_zeroad_species_match_their_json():
    d = shared("characters", "zeroad")
    species = json.loads((d / "characters.json").read_text())
    assert len(species) == 13
    for sp in species:
        c = _read(d / sp["file"])
        assert len(c.skeleton) == sp["joints"], sp["file"]
        assert list(c.animations) == [k["name"] for k in sp["clips"]], sp["file"]
        for k in sp["clips"]:
            m = c.animations[k["name"]]
            assert (m.num_frames, m.fps) == (k["frames"], k["fps"]), (sp["file"], k)
        assert c.skin_weights_renormalised is False
    assert len(_read(d / "wolf.glb").skeleton.roots) > 1


def test_all_378_biped_clips_match_their_json():
    d = shared("human", "zeroad")
    clips = json.loads((d / "biped_clips.json").read_text())
    n = 0
    for category, entries in clips.items():
        c = _read(d / f"biped_{category}.glb")
        assert len(c.skeleton) == 46
        assert sorted(c.animations) == sorted(e["clip"] for e in entries)
        for e in entries:
            m = c.animations[e["clip"]]
            assert m.fps == 30 and e["fps"] == 30
            assert m.num_frames == e["frames"], e
            n += 1
    assert n == 378


# ================================================================== writing
def _styled(m: Motion, seed: int = 0) -> Motion:
    """A visibly different clip on the same skeleton."""
    rng = np.random.default_rng(seed)
    noise = rot.a_to_q(0.3 * np.sin(np.linspace(0, 6, m.num_frames))[:, None, None] * rng.normal(size=(1, len(m.skeleton), 3)))
    q = rot.q_mul(m.local_rot, noise)
    q[::2] *= -1  # sign flips: the writer must make them hemisphere-continuous
    return m.replace(local_rot=q, root_pos=m.root_pos + np.array([0.0, 0.05, 0.2]) * np.arange(m.num_frames)[:, None] / m.num_frames,
                     name="styled")


def test_add_animation_wuson_roundtrip_and_untouched(tmp_path):
    src = shared(*WUSON)
    before = _sha(src)
    c = _read(src)
    new = _styled(c.animations["Wuson_Walk"])
    out = add_animations(src, tmp_path / "wuson_styled.glb", [new])
    assert _sha(src) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wuson_styled.glb"]  # no temp file left

    c2 = read_gltf(out)
    assert c2.skeleton.names == c.skeleton.names and c2.joint_nodes == c.joint_nodes
    got = c2.animations["styled"]
    assert got.num_frames == new.num_frames
    q32 = np.asarray(new.local_rot, np.float32).astype(np.float64)
    np.testing.assert_allclose(np.abs(np.sum(got.local_rot * q32 / np.linalg.norm(q32, axis=-1, keepdims=True), -1)), 1, atol=1e-6)
    np.testing.assert_allclose(got.root_pos, new.root_pos, atol=1e-6)
    for name, m in c.animations.items():  # existing animations read back identically
        np.testing.assert_array_equal(c2.animations[name].local_rot, m.local_rot)
        np.testing.assert_array_equal(c2.animations[name].root_pos, m.root_pos)

    # the written animation follows DESIGN §9
    doc, blob = _glb(out)
    a = doc["animations"][-1]
    assert a["name"] == "styled"
    inputs = {s["input"] for s in a["samplers"]}
    assert len(inputs) == 1
    tacc = doc["accessors"][inputs.pop()]
    assert tacc["min"] == [0.0] and abs(tacc["max"][0] - (new.num_frames - 1) / 30) < 1e-6
    assert {s["interpolation"] for s in a["samplers"]} == {"LINEAR"}
    targets = [(ch["target"]["node"], ch["target"]["path"]) for ch in a["channels"]]
    assert len(set(targets)) == len(targets)
    assert {n for n, _ in targets} == set(c.joint_nodes)
    assert [n for n, p in targets if p == "translation"] == [c.joint_nodes[0]]
    rot_out = [_floats(doc, blob, a["samplers"][ch["sampler"]]["output"]) for ch in a["channels"] if ch["target"]["path"] == "rotation"]
    for q in rot_out:
        assert np.all(np.abs(np.linalg.norm(q, axis=1) - 1) < 1e-6)
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0)  # hemisphere-continuous

    # meshes, skins, materials, nodes, existing animations: same JSON and the same bytes
    doc0, blob0 = _glb(src)
    n_old = len(doc0["animations"])
    for key in ("meshes", "skins", "materials", "nodes", "scenes"):
        assert _canon(doc[key]) == _canon(doc0[key]), key
    assert _canon(doc["animations"][:n_old]) == _canon(doc0["animations"])
    weights = _weights_accessors(doc0)
    for i in sorted(_referenced_accessors(doc0, n_old)):
        assert _canon(doc["accessors"][i]) == _canon(doc0["accessors"][i]), i
        if i in weights:  # the one allowed change: renormalised weights (by ~1e-6)
            w0, w1 = _floats(doc0, blob0, i), _floats(doc, blob, i)
            assert np.max(np.abs(w1 - w0)) < 1e-5 and np.any(w1 != w0)
        else:
            assert _accessor_bytes(doc, blob, i) == _accessor_bytes(doc0, blob0, i), i

    minetest = shared(*MINETEST)
    mt = _read(minetest)
    out_mt = add_animations(minetest, tmp_path / "mt_styled.glb", [_styled(mt.animations["anim"])], ["styled_walk"],
                            root_motion=False)
    doc_mt, blob_mt = _glb(out_mt)
    doc_mt0, blob_mt0 = _glb(minetest)
    for i in sorted(_referenced_accessors(doc_mt0, 1)):  # weights are normalised: every byte kept
        assert _accessor_bytes(doc_mt, blob_mt, i) == _accessor_bytes(doc_mt0, blob_mt0, i)
    assert all(ch["target"]["path"] == "rotation" for ch in doc_mt["animations"][-1]["channels"])

    reports = {Path(r["path"]).name: r for r in validate_many([src, out, out_mt])}
    assert reports["Testwuson.glb"]["codes"].get("ACCESSOR_WEIGHTS_NON_NORMALIZED", 0) > 0  # the input's flaw
    for name, new_index in (("wuson_styled.glb", n_old), ("mt_styled.glb", 1)):
        r = reports[name]
        assert r["numErrors"] == 0, (name, r["errors"][:5])
        ours = [m for m in r["messages"] if (m["pointer"] or "").startswith(f"/animations/{new_index}")]
        assert ours == [], ours  # not even a warning about the new animation


def test_add_animation_refuses_bad_requests(tmp_path):
    src = shared(*MINETEST)
    before = _sha(src)
    mt = _read(src)
    m = mt.animations["anim"]
    with pytest.raises(FormatError, match="input"):
        add_animations(src, src, [m.replace(name="x")])
    with pytest.raises(FormatError, match="already exist"):
        add_animations(src, tmp_path / "a.glb", [m])  # 'anim' is taken
    with pytest.raises(FormatError, match="distinct"):
        add_animations(src, tmp_path / "a.glb", [m, m], ["x", "x"])
    other = Skeleton(("Body", "Head", "Arm_Left", "Arm_Right", "Leg_Right", "Tail"), mt.skeleton.parents, mt.skeleton.offsets)
    with pytest.raises(FormatError, match="Tail"):
        add_animations(src, tmp_path / "a.glb", [Motion(other, m.local_rot, m.root_pos, m.fps, "x")])
    assert _sha(src) == before
    assert list(tmp_path.iterdir()) == []
    # joints in another order (same names and hierarchy) are matched by name
    perm = [0, 2, 1, 3, 4, 5]
    sk = mt.skeleton
    swapped = Skeleton(tuple(sk.names[i] for i in perm), sk.parents, sk.offsets[perm], sk.rest_rot[perm])
    out = add_animations(src, tmp_path / "b.glb", [Motion(swapped, m.local_rot[:, perm], m.root_pos, m.fps, "perm")])
    np.testing.assert_allclose(np.abs(np.sum(read_gltf(out).animations["perm"].local_rot * m.local_rot, -1)), 1, atol=1e-6)


def test_renormalise_weights_meets_the_validator_rule():
    rng = np.random.default_rng(3)
    w = rng.random((500, 4)).astype(np.float64)
    w[:, 3] *= rng.random(500) > 0.5
    w = (w / w.sum(1, keepdims=True)).astype(np.float32)
    w[:250] *= np.float32(1 + 3e-6)  # broken sums
    out, changed = renormalise_weights(w)
    assert changed[:250].all() and not changed[250:].any()
    np.testing.assert_array_equal(out[250:], w[250:])  # passing vertices are bit-identical
    acc = np.zeros(500, np.float32)
    for k in range(4):
        acc = acc + out[:, k]
    assert np.all(np.abs(acc.astype(np.float64) - 1) <= 2e-7 * (out != 0).sum(1))
    sw = read_skin_weights(shared(*WUSON))
    assert sum(s.changed for s in sw) > 0 and max(s.max_error for s in sw) < 1e-5
