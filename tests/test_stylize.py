"""The torch-free pipeline ``motions-runtime stylize`` / ``info`` on Wuson with a real
exported bundle (``tiny_bundle``, ``encoders_dir`` fixtures of conftest.py: the exporter's
own ``motions-export`` output): text, motion, image and video prompts, determinism, and
every bad input ending in exit code 2, a message that names the problem, and no file."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from gltf_validator import validate_many

pytestmark = pytest.mark.slow

WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
OTHER = REPO / "data" / "characters" / "minetest" / "mt_character.glb"  # another skeleton
TORCHLESS = REPO / "tests" / "torchless.py"
STEPS = "4"  # sampling steps in tests: the pipeline, not the model, is under test


def _torchless(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """``motions-runtime ARGS`` in a fresh interpreter in which ``import torch`` fails."""
    return subprocess.run([sys.executable, str(TORCHLESS), "-m", "motions_runtime.cli", *args],
                          capture_output=True, text=True, timeout=300, cwd=REPO, env=env)


@pytest.fixture(scope="module")
def style_bvh(tmp_path_factory) -> Path:
    """A canonical-skeleton BVH: the DeepMimic walk retargeted onto ``canonical_skeleton()``."""
    from motions_runtime.canonical import canonical_skeleton
    from motions_runtime.formats.bvh import write_bvh
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.retarget import retarget_to_canonical

    walk = retarget_to_canonical(read_deepmimic(REPO / "data" / "human" / "deepmimic" / "humanoid3d_walk.txt"))
    assert walk.skeleton.names == canonical_skeleton().names
    path = tmp_path_factory.mktemp("style") / "walk_canonical.bvh"
    write_bvh(path, walk)
    return path


@pytest.fixture(scope="module")
def flower() -> Path:
    import sklearn.datasets

    p = Path(sklearn.datasets.__file__).parent / "images" / "flower.jpg"
    if not p.is_file():
        pytest.skip(f"sklearn sample image not found: {p}")
    return p


def _read(path: Path):
    from motions_runtime.formats.gltf import read_gltf

    return read_gltf(path)


# --------------------------------------------------------------------------- acceptance
def test_stylize_torchless_text_motion_image(tmp_path, tiny_bundle, encoders_dir, style_bvh, flower):
    """Three prompt kinds through the CLI in processes without torch; each output keeps
    the original animations, adds two, validates, and reads back with the right frames
    and joints."""
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.formats.bvh import read_bvh
    from motions_runtime.formats.gltf import read_gltf

    src = _read(WUSON)
    man = load_bundle_manifest(tiny_bundle)
    before = WUSON.read_bytes()
    runs = {
        "text": (["--style", "an old man"], None, 2 * man.character["source_frames"]),  # default length
        "motion": (["--style-motion", str(style_bvh), "--frames", "40"], "walky", 40),
        "image": (["--style-image", str(flower), "--seconds", "1.5", "--in-place"], None,
                  int(round(1.5 * man.fps))),
    }
    outs = {}
    for kind, (prompt, name, frames) in runs.items():
        out = tmp_path / f"wuson_{kind}.glb"
        extra = ["--name", name] if name else []
        bvh = ["--bvh", str(tmp_path / f"{kind}.bvh")] if kind == "motion" else []
        r = _torchless("stylize", str(WUSON), "--bundle", str(tiny_bundle), "--encoders", str(encoders_dir), *prompt,
                       "--variations", "2", "--steps", STEPS, "--seed", "7", "-o", str(out), *extra, *bvh)
        assert r.returncode == 0, (kind, r.stderr[-2000:])
        assert "torch is blocked" not in r.stderr
        outs[kind] = (out, frames)
    assert WUSON.read_bytes() == before
    expected_names = {"text": "stylized_an_old_man", "motion": "walky", "image": "stylized_flower"}
    for kind, (out, frames) in outs.items():
        ch = read_gltf(out, fps=man.fps)           # the new clips' keys are at the bundle's rate
        new = sorted(set(ch.animations) - set(src.animations))
        assert set(src.animations) <= set(ch.animations)
        assert new == [f"{expected_names[kind]}_0", f"{expected_names[kind]}_1"], (kind, new)
        for n in new:
            m = ch.animations[n]
            assert m.num_frames == frames, (kind, n, m.num_frames)
            assert set(m.skeleton.names) == set(src.skeleton.names) and ch.skeleton.same_topology(src.skeleton)
            assert np.all(np.isfinite(m.local_rot)) and np.all(np.isfinite(m.root_pos))
        a, b = (ch.animations[n] for n in new)
        assert not np.allclose(a.local_rot, b.local_rot, atol=1e-4)  # two different samples
        orig = read_gltf(out, fps=src.fps)
        for n in src.animations:  # the originals are untouched
            np.testing.assert_allclose(orig.animations[n].local_rot, src.animations[n].local_rot, atol=1e-6)
    # in place: the root's horizontal position never moves
    img = read_gltf(outs["image"][0], fps=man.fps).animations["stylized_flower_0"]
    world = img.root_pos @ img.skeleton.base[:3, :3].T + img.skeleton.base[:3, 3]
    assert np.ptp(world[:, [0, 2]], axis=0).max() < 1e-5 and np.ptp(world[:, 1]) > 0
    # one BVH per variation, same frames and joints
    for i in range(2):
        bv = read_bvh(tmp_path / f"motion_{i}.bvh")
        assert bv.num_frames == 40 and set(bv.skeleton.names) == set(src.skeleton.names)
    reports = validate_many([o for o, _ in outs.values()])
    for rep in reports:
        assert rep["numErrors"] == 0, (rep["path"], rep["errors"][:5])


def test_same_seed_same_bytes_and_other_seed_other_motion(tmp_path, tiny_bundle, encoders_dir, style_bvh):
    from motions_runtime.cli import main

    def run(seed: int, out: Path) -> Path:
        assert main(["stylize", str(WUSON), "--bundle", str(tiny_bundle), "--encoders", str(encoders_dir),
                     "--style-motion", str(style_bvh), "--frames", "24", "--steps", STEPS, "--variations", "2",
                     "--sampler", "ddpm", "--seed", str(seed), "-o", str(out)]) == 0
        return out

    a, b, c = run(3, tmp_path / "a.glb"), run(3, tmp_path / "b.glb"), run(4, tmp_path / "c.glb")
    assert a.read_bytes() == b.read_bytes()
    ma, mc = _read(a).animations, _read(c).animations
    name = "stylized_walk_canonical_0"
    assert not np.allclose(ma[name].local_rot, mc[name].local_rot, atol=1e-4)


def test_library_api_progress_and_default_bundle(tmp_path, monkeypatch, tiny_bundle, encoders_dir, style_bvh):
    """``stylize`` as a library call: the progress callback sees every step, the default
    bundle is found through $MOTIONS_MODELS, and a character no bundle fits is refused
    with the list of bundles."""
    from motions_runtime.stylize import Prompt, StylizeError, find_bundle, stylize, write_outputs

    models = tmp_path / "models"
    shutil.copytree(tiny_bundle, models / "wuson")
    monkeypatch.setenv("MOTIONS_MODELS", str(models))
    assert find_bundle(_read(WUSON).skeleton, WUSON.name).resolve() == (models / "wuson").resolve()
    seen = []
    motions = stylize(WUSON, None, Prompt.motion(style_bvh), frames=16, variations=3, seed=1, steps=5,
                      encoders_dir=encoders_dir, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(i, 5) for i in range(1, 6)]
    assert [m.num_frames for m in motions] == [16] * 3 and motions[0].name == "stylized_walk_canonical_0"
    paths = write_outputs(WUSON, motions, tmp_path / "lib.glb", name="lib", bvh_path=tmp_path / "lib.bvh")
    assert [p.name for p in paths] == ["lib.glb", "lib_0.bvh", "lib_1.bvh", "lib_2.bvh"]
    with pytest.raises(StylizeError, match="no bundle fits") as e:
        stylize(OTHER, None, Prompt.text("sad"), steps=2, encoders_dir=encoders_dir)
    assert "wuson" in str(e.value)


def test_loop_is_closed_and_cut_where_its_seam_is_smoothest(tiny_bundle, encoders_dir, style_bvh):
    """``--loop`` end to end: F + 1 frames, the last the first again, starting where the
    source clip starts; without planting, cut at the smoothest of its F possible seams.
    (Planted, the loop is cut at the smoothest seam of the clip planted three times in a
    row, whose copies differ where a foot never lifts: the 2-step model's feet shuffle.)"""
    from motions_runtime.looping import loop_poses, seam_ratios
    from motions_runtime.stylize import Prompt, stylize

    for plant in (False, True):
        for m in stylize(WUSON, tiny_bundle, Prompt.motion(style_bvh), frames=24, variations=2, seed=3, steps=4,
                         encoders_dir=encoders_dir, loop=True, plant_feet=plant):
            assert m.num_frames == 25
            np.testing.assert_allclose(m.local_rot[-1], m.local_rot[0], atol=1e-12)
            if plant:
                continue
            pos = loop_poses(m.slice(0, 24))
            pos = np.concatenate([pos, pos])
            costs = [max(r["pose_ratio"], r["velocity_ratio"]) for r in (seam_ratios(pos[c: c + 24]) for c in range(24))]
            assert costs[0] <= min(costs) * (1 + 1e-6) + 1e-9 < np.median(costs)


def test_video_prompt(tmp_path, tiny_bundle, encoders_dir, flower):
    from PIL import Image

    from motions_runtime.cli import main

    im = Image.open(flower).convert("RGB").resize((96, 64))
    gif = tmp_path / "clip.gif"
    im.save(gif, save_all=True, append_images=[im.rotate(a) for a in (5, 10, 15, 20, 25)], duration=100, loop=0)
    out = tmp_path / "video.glb"
    assert main(["stylize", str(WUSON), "--bundle", str(tiny_bundle), "--encoders", str(encoders_dir),
                 "--style-video", str(gif), "--frames", "12", "--steps", STEPS, "-o", str(out)]) == 0
    assert "stylized_clip_0" in _read(out).animations


def test_info(capsys, tiny_bundle):
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.cli import main

    man = load_bundle_manifest(tiny_bundle)
    assert main(["info", str(tiny_bundle)]) == 0
    text = capsys.readouterr().out
    assert f"{len(man.skeleton['names'])} joints" in text and man.character["source_file"] in text
    assert man.encoders["sha256"] in text and "denoiser.onnx" in text and "integrity  ok" in text
    assert "parity" in text and "fps" in text


def test_prompt_vectors_with_the_real_encoders(tiny_bundle, encoders_dir, flower):
    """The image route (preprocess, image_encoder.onnx, ConSE over class_text_emb.npy)
    lands near the words for what the picture shows; text and image codes come from the
    bank, motion codes from style_encoder.onnx."""
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.prompt_encoding import Prompt, PromptEncoder

    pe = PromptEncoder(load_bundle_manifest(tiny_bundle), encoders_dir)
    china = flower.with_name("china.jpg")
    words = ["a flower", "a palace", "a sports car", "a dog"]
    text = np.stack([pe.text_vector(w) for w in words])  # (4, 384) unit rows
    np.testing.assert_allclose(np.linalg.norm(text, axis=1), 1.0, atol=1e-5)
    assert np.argmax(text @ pe.image_vector(flower)) == 0
    assert np.argmax(text @ pe.image_vector(china)) == 1
    code = pe.encode(Prompt.text("an old man walking"))
    c = int(load_bundle_manifest(tiny_bundle).configs["style_model"]["encoder"]["dim"])
    assert code.f_p.shape == code.mu.shape == code.sigma.shape == (c,) and np.all(code.sigma > 0)
    assert len(code.nearest) == 3 and code.z is not None


# --------------------------------------------------------------------------- bad input
@pytest.fixture
def broken_bundle(tmp_path, tiny_bundle) -> Path:
    """A copy of the bundle with one byte of denoiser.onnx changed."""
    b = tmp_path / "broken"
    shutil.copytree(tiny_bundle, b)
    p = b / "denoiser.onnx"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))
    return b


def _bad_cases(tmp_path: Path, bundle: Path, encoders: Path, broken: Path) -> dict:
    garbage = tmp_path / "not_an_image.png"
    garbage.write_bytes(b"\x89PNG\r\n\x1a\n this is not really a png")
    common = ["--bundle", str(bundle), "--encoders", str(encoders), "--steps", "2"]
    return {
        "tampered bundle": ([str(WUSON), "--bundle", str(broken), "--encoders", str(encoders), "--style", "sad"],
                            ["denoiser.onnx", "sha256 mismatch"]),
        "skeleton mismatch": ([str(OTHER), *common, "--style", "sad"], ["does not match", "only in"]),
        "frames 0": ([str(WUSON), *common, "--style", "sad", "--frames", "0"], ["frames must be >="]),
        "alpha 2": ([str(WUSON), *common, "--style", "sad", "--alpha", "2"], ["alpha must be in [0, 1]"]),
        "unreadable image": ([str(WUSON), *common, "--style-image", str(garbage)], ["not_an_image.png", "cannot read image"]),
        "empty text": ([str(WUSON), *common, "--style", "  "], ["text prompt is empty"]),
        "missing encoders": ([str(WUSON), "--bundle", str(bundle), "--encoders", str(tmp_path / "no_encoders"),
                              "--style", "sad"], ["encoders directory not found", "--encoders DIR"]),
        "missing style motion": ([str(WUSON), *common, "--style-motion", str(tmp_path / "nope.bvh")], ["nope.bvh", "not found"]),
        "steps too many": ([str(WUSON), *common[:4], "--style", "sad", "--steps", "5000"], ["steps must be <="]),
    }


def test_bad_inputs_exit_2_with_message_and_no_output(tmp_path, capsys, tiny_bundle, encoders_dir, broken_bundle):
    from motions_runtime.cli import main

    for label, (args, words) in _bad_cases(tmp_path, tiny_bundle, encoders_dir, broken_bundle).items():
        out = tmp_path / f"{label.replace(' ', '_')}.glb"
        rc = main(["stylize", *args, "-o", str(out), "--bvh", str(tmp_path / "x.bvh")])
        err = capsys.readouterr().err
        assert rc == 2, (label, err)
        assert err.startswith("motions-runtime: error: "), (label, err)
        for w in words:
            assert w in err, (label, w, err)
        assert not out.exists(), label
        assert not list(tmp_path.glob("*.bvh")) and not list(tmp_path.glob(".*.tmp")), label


def test_output_never_the_input_and_tampered_bundle_torchless(tmp_path, tiny_bundle, encoders_dir, broken_bundle):
    copy = tmp_path / "wuson.glb"
    shutil.copy(WUSON, copy)
    before = copy.read_bytes()
    r = _torchless("stylize", str(copy), "--bundle", str(tiny_bundle), "--encoders", str(encoders_dir),
                   "--style", "sad", "--steps", "2", "-o", str(tmp_path / "." / "wuson.glb"))
    assert r.returncode == 2 and "refusing to overwrite" in r.stderr and copy.read_bytes() == before
    out = tmp_path / "out.glb"
    r = _torchless("stylize", str(WUSON), "--bundle", str(broken_bundle), "--encoders", str(encoders_dir),
                   "--style", "sad", "-o", str(out))
    assert r.returncode == 2 and "sha256 mismatch" in r.stderr and not out.exists()
    r = _torchless("info", str(broken_bundle))
    assert r.returncode == 2 and "denoiser.onnx" in r.stderr and "sha256 mismatch" in r.stderr


# --------------------------------------------------------------------------- sessions
def test_graph_checks_manifest_io_and_feeds(tiny_bundle):
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.onnx_session import Graph, GraphIOError, Optimization, TensorSpec

    man = load_bundle_manifest(tiny_bundle)
    entry = man.graphs["denoiser"]
    g = Graph.from_manifest_entry(tiny_bundle, entry, optimization=Optimization.DISABLE)
    assert g.session.get_providers() == ["CPUExecutionProvider"]
    d = man.feature_layout["dim"]
    c = int(man.configs["style_model"]["encoder"]["dim"])
    feeds = dict(x_s=np.zeros((2, 10, d), np.float32), s=np.full(2, 999.0, np.float32), f_p=np.zeros((2, c)),
                 mu=np.zeros((2, c)), sigma=np.ones((2, c)), alpha=np.ones(2))
    assert g.run(**feeds)["x0"].shape == (2, 10, d)
    with pytest.raises(GraphIOError, match="axis 'batch' is 2 in 'x_s' but 3 in 's'"):
        g.run(**{**feeds, "s": np.zeros(3, np.float32)})
    with pytest.raises(GraphIOError, match=f"axis 2 is {d + 1}, expected {d}"):
        g.run(**{**feeds, "x_s": np.zeros((2, 10, d + 1), np.float32)})
    with pytest.raises(GraphIOError, match="is int64, expected float32"):
        g.run(**{**feeds, "alpha": np.ones(2, np.int64)})
    wrong = [TensorSpec.from_dict(t, "m") for t in entry["inputs"]]
    wrong[0] = TensorSpec("x_s", "float32", ("batch", "frames", d + 3))
    with pytest.raises(GraphIOError, match=f"input 'x_s' axis 2 is {d}, the manifest says {d + 3}"):
        Graph(tiny_bundle / entry["file"], wrong, [TensorSpec.from_dict(t, "m") for t in entry["outputs"]])
    with pytest.raises(GraphIOError, match="cannot load the graph"):
        Graph(tiny_bundle / "manifest.json", wrong, [])
