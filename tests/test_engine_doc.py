"""docs/engine-integration.md against the real exported graphs and the reference code:
the I/O table equals what ONNX Runtime reads from every graph (names, dtypes, shapes with
their dynamic axes), the manifest keys are all documented, and the worked examples and
pseudo-code (timestep pairs, tokeniser ids, the DDIM loop, the feature decode) give what
the runtime computes."""

from __future__ import annotations

import re

import numpy as np
import onnxruntime as ort
import pytest
from conftest import REPO

DOC = REPO / "docs" / "engine-integration.md"
ORT_TYPES = {"tensor(float)": "float32", "tensor(int64)": "int64"}


def _doc() -> str:
    return DOC.read_text(encoding="utf-8")


def _io_table() -> list[dict]:
    text = _doc()
    m = re.search(r"<!-- io-table -->\n(.*?)<!-- /io-table -->", text, re.S)
    assert m, "the I/O table markers are missing"
    rows = []
    for line in m.group(1).strip().splitlines()[2:]:  # skip header and |---|
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        graph, io, name, dtype, shape = cells
        dims = [d.strip() for d in shape.strip("[]").split(",")]
        rows.append({"graph": graph, "io": io, "name": name, "dtype": dtype, "shape": dims})
    return rows


def _resolve(dims: list[str], sizes: dict[str, int]) -> list:
    """Doc shape entries: ints, symbols (D, C) or dynamic axis names."""
    return [int(d) if d.isdigit() else sizes.get(d, d) for d in dims]


def _session_io(path) -> list[dict]:
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    out = []
    for io, vals in (("input", sess.get_inputs()), ("output", sess.get_outputs())):
        for v in vals:
            out.append({"io": io, "name": v.name, "dtype": ORT_TYPES.get(v.type, v.type), "shape": list(v.shape)})
    return out


@pytest.mark.slow  # needs the exported bundle and encoders (session fixtures)
def test_io_table_matches_the_exported_graphs(tiny_bundle, encoders_dir):
    from motions_runtime.bundle import load_bundle_manifest, load_encoders_manifest

    man = load_bundle_manifest(tiny_bundle)
    enc = load_encoders_manifest(encoders_dir)
    sizes = {"D": int(man.feature_layout["dim"]), "C": int(man.configs["style_model"]["encoder"]["dim"])}
    files = {g: man.path / s["file"] for g, s in man.graphs.items()}
    files["text_encoder"] = enc.text_encoder
    files["image_encoder"] = enc.image_encoder
    rows = _io_table()
    assert {r["graph"] for r in rows} == set(files)
    for graph, path in files.items():
        doc = [{"io": r["io"], "name": r["name"], "dtype": r["dtype"], "shape": _resolve(r["shape"], sizes)}
               for r in rows if r["graph"] == graph]
        actual = _session_io(path)
        assert doc == actual, (graph, doc, actual)
        if graph in man.graphs:  # and the manifest says the same as the graph
            spec = man.graphs[graph]
            listed = [{"io": io, "name": t["name"], "dtype": t["dtype"], "shape": t["shape"]}
                      for io, key in (("input", "inputs"), ("output", "outputs")) for t in spec[key]]
            assert listed == actual, graph
    dynamic = {d for r in rows for d in r["shape"] if not d.isdigit() and d not in sizes}
    assert dynamic == {"batch", "frames", "tokens"}


def test_every_manifest_key_is_documented():
    from motions_runtime.bundle import BUNDLE_KEYS, ENCODERS_KEYS

    text = _doc()
    schema = text[text.index("## 2. `manifest.json`"):text.index("## 3.")]
    for k in BUNDLE_KEYS:
        assert f"| `{k}` |" in schema, k
    for k in ENCODERS_KEYS:
        assert f"`{k}`" in text, k


def test_timestep_pairs_example():
    from motions_runtime.diffusion import Sampler, cosine_schedule, timestep_pairs

    text = _doc()
    m = re.search(r"<!-- pairs T=(\d+) K=(\d+) -->\n`([^`]*)`", text)
    assert m
    t, k = int(m.group(1)), int(m.group(2))
    pairs = [tuple(int(x) for x in p) for p in re.findall(r"\((-?\d+), (-?\d+)\)", m.group(3))]
    assert pairs == timestep_pairs(cosine_schedule(t), k, Sampler.DDIM)


@pytest.mark.slow
def test_tokeniser_example(encoders_dir):
    from motions_runtime.bundle import load_encoders_manifest
    from motions_runtime.prompts import Tokenizer

    m = re.search(r'Example: `"([^"]+)"` → `input_ids = \[([\d, ]+)\]`', _doc())
    assert m
    ids, mask = Tokenizer.from_file(load_encoders_manifest(encoders_dir).tokenizer).encode(m.group(1))
    assert ids[0].tolist() == [int(x) for x in m.group(2).split(",")] and mask.all()


def test_documented_ddim_and_ddpm_loops_equal_the_sampler():
    """§5.1-5.3 transcribed literally, against diffusion.sample with the same noise."""
    from motions_runtime import diffusion as dif

    T, K, shape = 1000, 7, (2, 5, 3)
    s_, max_beta = 0.008, 0.999
    i = np.arange(T + 1) / T
    f = np.cos((i + s_) / (1 + s_) * np.pi / 2) ** 2
    beta = np.maximum(np.minimum(1 - f[1:] / f[:-1], max_beta), 1e-12)
    abar = np.cumprod(1 - beta)
    ab = lambda t: 1.0 if t < 0 else abar[t]  # noqa: E731
    ts = np.round(np.linspace(T - 1, 0, K)).astype(int)
    pairs = list(zip(ts, list(ts[1:]) + [-1]))
    target = np.random.default_rng(0).standard_normal(shape)

    def denoiser(x, t):  # any deterministic function of (x, t)
        return 0.5 * target + 0.1 * np.tanh(x) + 1e-4 * t

    for sampler, eta in (("ddim", 0.0), ("ddim", 0.7), ("ddpm", 0.0)):
        rng = np.random.default_rng(5)
        x = rng.standard_normal(shape)
        x_t0 = x.copy()
        for t, tp in pairs:
            x0 = denoiser(x.astype(np.float32), t)
            if tp == -1:
                x = x0
            elif sampler == "ddim":
                a_t, a_p = ab(t), ab(tp)
                eps = (x - np.sqrt(a_t) * x0) / np.sqrt(1 - a_t)
                sig = eta * np.sqrt((1 - a_p) / (1 - a_t)) * np.sqrt(1 - a_t / a_p)
                x = np.sqrt(a_p) * x0 + np.sqrt(max(1 - a_p - sig**2, 0)) * eps
                if eta > 0:
                    x = x + sig * rng.standard_normal(shape)
            else:
                a_t, a_p = ab(t), ab(tp)
                al = a_t / a_p
                be = 1 - al
                mean = np.sqrt(a_p) * be / (1 - a_t) * x0 + np.sqrt(al) * (1 - a_p) / (1 - a_t) * x
                x = mean + np.sqrt(be * (1 - a_p) / (1 - a_t)) * rng.standard_normal(shape)
        ref = dif.sample(denoiser, dif.cosine_schedule(T, s_, max_beta), shape, sampler=dif.Sampler(sampler),
                         steps=K, eta=eta, rng=np.random.default_rng(5))
        np.testing.assert_allclose(x, ref, rtol=1e-5, atol=1e-5, err_msg=sampler)
        assert not np.allclose(x, x_t0)


def test_documented_joint_translation_decode_equals_features_to_motion():
    """§6.3's joint translations transcribed: t·L in the parent's frame, plus joint 0's
    local translation for a joint that is itself a root."""
    from motions_runtime.features import FeatureLayout, features_to_motion
    from motions_runtime.skeleton import Skeleton

    rng = np.random.default_rng(4)
    n, frames, L = 4, 7, 2.5
    sk = Skeleton(("a", "b", "c", "d"), np.array([-1, 0, 1, -1]), rng.standard_normal((n, 3)))
    lay = FeatureLayout(n, translated=(2, 3))
    feats = rng.standard_normal((frames, lay.dim))
    for in_place in (False, True):
        m = features_to_motion(feats, sk, 30.0, L, root_motion=not in_place, layout=lay)
        t = feats[:, 6 * n + 3:].reshape(frames, 2, 3) * L
        np.testing.assert_allclose(m.joint_pos[:, 0], t[:, 0], atol=1e-9)                 # c: has a parent
        np.testing.assert_allclose(m.joint_pos[:, 1], t[:, 1] + m.root_pos, atol=1e-9)    # d: a root


def test_documented_feature_decode_equals_features_to_motion():
    """§6 transcribed literally (Gram-Schmidt, Shepperd, continuity, root integration
    through base) against features.features_to_motion on a skeleton with a base."""
    from motions_runtime.features import features_to_motion
    from motions_runtime.rotations import e_to_q, trs_to_matrix
    from motions_runtime.skeleton import Skeleton

    rng = np.random.default_rng(3)
    n, frames, L = 4, 9, 1.7
    base = trs_to_matrix(np.array([0.3, 0.1, -2.0]), e_to_q(np.array([-90.0, 0, 0]), "XYZ", degrees=True),
                         np.ones(3) * 0.01)
    sk = Skeleton(("a", "b", "c", "d"), np.array([-1, 0, 1, 1]), rng.standard_normal((n, 3)), base=base)
    feats = rng.standard_normal((frames, 6 * n + 3))
    for in_place in (False, True):
        m = features_to_motion(feats, sk, 30.0, L, start_xz=(0.4, -0.2), root_motion=not in_place)
        q = np.zeros((frames, n, 4))
        for f in range(frames):
            for j in range(n):
                a, b = feats[f, 6 * j:6 * j + 3], feats[f, 6 * j + 3:6 * j + 6]
                c0 = a / np.linalg.norm(a)
                b2 = b - (c0 @ b) * c0
                c1 = b2 / np.linalg.norm(b2)
                R = np.stack([c0, c1, np.cross(c0, c1)], axis=1)
                tr = np.trace(R)
                big = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
                v = [np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], 1 + tr]),
                     np.array([1 + R[0, 0] - R[1, 1] - R[2, 2], R[0, 1] + R[1, 0], R[0, 2] + R[2, 0], R[2, 1] - R[1, 2]]),
                     np.array([R[0, 1] + R[1, 0], 1 - R[0, 0] + R[1, 1] - R[2, 2], R[1, 2] + R[2, 1], R[0, 2] - R[2, 0]]),
                     np.array([R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 - R[0, 0] - R[1, 1] + R[2, 2], R[1, 0] - R[0, 1]])][big]
                v = v / np.linalg.norm(v)
                q[f, j] = -v if v[3] < 0 else v
                if f > 0 and q[f, j] @ q[f - 1, j] < 0:
                    q[f, j] = -q[f, j]
        root = feats[:, 6 * n:]
        X, Z = np.full(frames, 0.4), np.full(frames, -0.2)
        if not in_place:
            X[1:] += np.cumsum(root[1:, 0] * L)
            Z[1:] += np.cumsum(root[1:, 1] * L)
        world = np.stack([X, root[:, 2] * L, Z], axis=1)
        local = (np.linalg.inv(base[:3, :3]) @ (world - base[:3, 3]).T).T
        np.testing.assert_allclose(m.local_rot, q, atol=1e-9)
        np.testing.assert_allclose(m.root_pos, local, atol=1e-9)
