"""Hostile inputs (docs/reliability.md): resource limits checked before allocating, one schema check
for glTF JSON and the bundle manifest, degenerate rest data, and the CLI's one-line
failures (Ctrl-C, SIGTERM, unwritable output, name clashes, bad prompts and names, pinned
bundle ids), style banks refused by their headers, the files a glTF may name, and outputs
that cannot leave a temporary file behind. Each case is one a report or the fuzzer
(benchmarks/fuzz_inputs.py) found."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import struct
import sys
import urllib.parse
import zlib
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from motions_runtime import limits
from motions_runtime.bundle import BundleError, load_bundle_manifest
from motions_runtime.cli import main
from motions_runtime.errors import FormatError, MotionsError, SkeletonError
from motions_runtime.formats.bvh import read_bvh
from motions_runtime.formats.deepmimic import read_deepmimic
from motions_runtime.formats.egg import parse_egg
from motions_runtime.formats.gltf import add_animations, read_gltf
from motions_runtime.prompts import PromptError, load_image
from motions_runtime.stylize import bundle_info
from test_gltf import _glb, _tiny_character, _write_glb

BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
WUSON = REPO / "data" / "characters" / "wuson" / "Testwuson.glb"
DEEPMIMIC = REPO / "data" / "human" / "deepmimic"

BVH_HEAD = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\n"


def _one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg and msg.strip()
    return msg


# ------------------------------------------------------------------ resource limits
@pytest.mark.parametrize("motion, match", [
    ("Frames: 10000000\nFrame Time: 0.0333\n", "over the limit"),  # 151 bytes, no channels
    ("Frames: 1\nFrame Time: 1000\n0 0 0\n", r"Frame Time 1000 s is outside"),
    ("Frames: 1\nFrame Time: 1e-300\n0 0 0\n", r"Frame Time 1e-300 s is outside"),
])
def test_bvh_declared_frames_and_frame_times(tmp_path, motion, match):
    head = BVH_HEAD if "10000000" not in motion else BVH_HEAD.replace(" CHANNELS 3 Xposition Yposition Zposition\n", "")
    p = tmp_path / "x.bvh"
    p.write_text(head + motion)
    with pytest.raises(FormatError, match=match) as e:
        read_bvh(p)
    _one_line(e)


def test_deepmimic_huge_frame_duration(tmp_path):
    doc = json.loads((DEEPMIMIC / "humanoid3d_walk.txt").read_text())
    doc["Frames"] = doc["Frames"][:3]
    for f in doc["Frames"]:
        f[0] = 1e6
    p = tmp_path / "clip.txt"
    p.write_text(json.dumps(doc))
    with pytest.raises(FormatError, match="duration 1e\\+06 s is outside"):
        read_deepmimic(p, DEEPMIMIC / "humanoid.urdf")


def test_motion_resample_refuses_huge_clips():
    from motions_runtime.motion import Motion
    from motions_runtime.skeleton import Skeleton

    sk = Skeleton(("a", "b"), np.array([-1, 0]), np.zeros((2, 3)))
    m = Motion(sk, np.tile([0, 0, 0, 1.0], (3, 2, 1)), np.zeros((3, 3)), 0.001)  # 2000 s
    with pytest.raises(SkeletonError, match="over the limit"):
        m.resample(1000.0)
    with pytest.raises(SkeletonError, match="over the limit"):
        m.time_scaled(1e9)


def test_egg_zlib_bomb_is_refused_before_inflating(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_TEXT_BYTES", 1 << 20)
    p = tmp_path / "bomb-walk.egg.pz"
    p.write_bytes(zlib.compress(b"<Table> {" + b" 0" * (1 << 20), 9))  # 2 MB of text in ~2 KB
    with pytest.raises(FormatError, match="inflates to more than the limit") as e:
        parse_egg(p)
    _one_line(e)


def test_egg_deep_nesting(tmp_path):
    p = tmp_path / "deep.egg"
    p.write_text("<Group> g {" * 2000 + "}" * 2000)
    with pytest.raises(FormatError, match="nest deeper"):
        parse_egg(p)


def _png_header(w: int, h: int) -> bytes:
    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))


def test_image_pixel_limit_before_decoding(tmp_path):
    pytest.importorskip("PIL")
    p = tmp_path / "big.png"
    p.write_bytes(_png_header(12000, 12000))  # 144 M pixels, under Pillow's own error limit
    assert 12000 * 12000 > limits.MAX_IMAGE_PIXELS
    with pytest.raises(PromptError, match="12000 x 12000 pixels is outside") as e:
        load_image(p)
    _one_line(e)
    fifo = tmp_path / "pipe.png"
    if hasattr(os, "mkfifo"):
        os.mkfifo(fifo)
        with pytest.raises(PromptError, match="not a regular file"):
            load_image(fifo)


def test_corrupt_gif_prompt_is_one_line(tmp_path):
    """fuzzer: a mutated GIF made imageio raise struct.error (a traceback before)."""
    pytest.importorskip("imageio")
    from motions_runtime.prompts import load_video_frames

    p = tmp_path / "x.gif"
    p.write_bytes(b"GIF89a\x14\x00\x0c\x00\xf7\x00")
    with pytest.raises(PromptError) as e:
        load_video_frames(p)
    _one_line(e)


# ------------------------------------------------------------------ glTF schema and limits
def _edit(tmp_path: Path, edit) -> Path:
    doc, blob = _glb(_tiny_character(tmp_path))
    doc = json.loads(json.dumps(doc))
    out = edit(doc)
    p = tmp_path / "edited.glb"
    if isinstance(out, bytes):  # the JSON chunk itself
        js = out + b" " * (-len(out) % 4)
        blob = blob + b"\0" * (-len(blob) % 4)
        p.write_bytes(b"glTF" + struct.pack("<II", 2, 28 + len(js) + len(blob)) + struct.pack("<I", len(js)) + b"JSON"
                      + js + struct.pack("<I", len(blob)) + b"BIN\0" + blob)
        return p
    return _write_glb(p, doc, blob)


def _set(path: str, value):
    def edit(doc):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        d = doc
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return edit


@pytest.mark.parametrize("edit, match", [
    (_set("nodes.0.children", 7), r"nodes\[0\].children must be a list of indices"),
    (_set("buffers", [1]), r"buffers\[0\] must be an object"),
    (_set("buffers.0.byteLength", "abc"), r"buffers\[0\].byteLength must be an integer >= 0"),
    (_set("bufferViews.1.byteOffset", -12), r"bufferViews\[1\].byteOffset must be an integer >= 0"),
    (_set("accessors.1.byteOffset", -12), r"accessors\[1\].byteOffset must be an integer >= 0"),
    (_set("accessors.1.count", -1), r"accessors\[1\].count must be an integer >= 0"),
    (_set("accessors.1.count", 2_000_000_000), r"accessors\[1\].count 2000000000 is over the limit"),
    (_set("nodes.2.rotation", [0, 0, 0, 0]), "zero quaternion"),
    (_set("nodes.2.scale", [1, 0, 1]), "zero component"),
    (_set("nodes.2.translation", [0, "x", 0]), r"nodes\[2\].translation must be a list of 3 finite numbers"),
    (_set("animations.0.samplers.0.interpolation", ["LINEAR"]), "interpolation must be one of"),
    (_set("skins.0.joints", [2, 99]), r"skins\[0\].joints\[1\] must be an index into 'nodes'"),
    (_set("extras", json.loads("[" * 500 + "]" * 500)), "nests deeper than"),
    (lambda doc: json.dumps(doc).replace('"extras"', '"x"').encode()[:-1] + b', "extras": ' + b"[" * 100000
     + b"]" * 100000 + b"}", "nests deeper than"),
    (lambda doc: json.dumps(doc).replace('"asset": {', '"asset": {"extras": NaN, ').encode(), "NaN is not a JSON number"),
])
def test_gltf_type_confusion_is_one_format_error(tmp_path, edit, match):
    p = _edit(tmp_path, edit)
    with pytest.raises(FormatError, match=match) as e:
        read_gltf(p)
    _one_line(e)


def test_gltf_key_times_and_bufferless_accessors(tmp_path):
    # a key time of 1e7 s, NaN key times, an accessor of 2e8 elements with no bufferView
    doc, blob = _glb(_tiny_character(tmp_path))
    t_acc = doc["animations"][0]["samplers"][0]["input"]
    view = doc["bufferViews"][doc["accessors"][t_acc]["bufferView"]]
    for value, match in ((1e7, "over the limit of 86400 s"), (float("nan"), "NaN or infinite")):
        b = bytearray(blob)
        struct.pack_into("<f", b, view.get("byteOffset", 0) + 8, value)
        p = _write_glb(tmp_path / "t.glb", doc, bytes(b))
        with pytest.raises(FormatError, match=match):
            read_gltf(p)
    d2 = json.loads(json.dumps(doc))
    d2["accessors"][t_acc] = {"componentType": 5126, "count": 50_000_000, "type": "SCALAR"}
    with pytest.raises(FormatError, match="no bufferView and declares 50000000"):
        read_gltf(_write_glb(tmp_path / "z.glb", d2, blob))


def test_gltf_long_node_chain_is_linear(tmp_path):
    """A chain of 20 000 nodes: the cycle check is linear (it was quadratic: a hang)."""
    doc, blob = _glb(_tiny_character(tmp_path))
    n0 = len(doc["nodes"])
    chain = [{"name": f"c{i}", "children": [n0 + i + 1]} for i in range(20000)] + [{"name": "end"}]
    doc["nodes"] += chain
    doc["scenes"][0]["nodes"].append(n0)
    c = read_gltf(_write_glb(tmp_path / "chain.glb", doc, blob), fps=20)
    assert c.skeleton.num_joints == 4


# ------------------------------------------------------------------ manifest schema
def _bundle_copy(tmp_path: Path, edit) -> Path:
    dst = tmp_path / "bundle"
    shutil.copytree(BUNDLE, dst)
    d = json.loads((dst / "manifest.json").read_text())
    edit(d)
    (dst / "manifest.json").write_text(json.dumps(d))
    return dst


@pytest.mark.parametrize("edit, match", [
    (_set("fps", "abc"), "fps must be a number"),
    (_set("schedule.num_steps", "many"), "schedule.num_steps must be an integer"),
    (_set("sampler_defaults", {}), "sampler_defaults: missing key 'sampler'"),
    (_set("configs", {"style_model": 7}), "configs.style_model must be an object"),
    (_set("character.source_frames", 10 ** 9), "character.source_frames must be an integer in 1..100000"),
    (_set("norm.std", [0.0]), "norm.std must be a list of"),
    (_set("skeleton.parents", "x"), "skeleton.parents must be a list"),
    (_set("files", {"/etc/passwd": "0" * 64}), "not a relative path inside the directory"),
    (_set("length_unit", 1e200), "length_unit must be"),            # fuzz case 909: numpy overflow warning
])
def test_manifest_type_confusion_is_one_bundle_error(tmp_path, capsys, edit, match):
    _one_bundle_error(tmp_path, capsys, edit, match, shown=match.split(" ")[0])


def _one_bundle_error(tmp_path, capsys, edit, match: str, shown: str) -> None:
    """The edited bundle raises one one-line BundleError matching ``match``, and ``info``
    prints one line containing ``shown``."""
    b = _bundle_copy(tmp_path, edit)
    with pytest.raises(BundleError, match=match) as e:
        load_bundle_manifest(b)
    _one_line(e)
    assert main(["info", str(b)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and shown in err[0]


def test_manifest_configs_without_style_model_loads(tmp_path):
    b = _bundle_copy(tmp_path, _set("configs", {}))
    assert load_bundle_manifest(b).configs == {}


@pytest.mark.skipif(sys.platform == "win32", reason="symlinks")
def test_info_never_touches_paths_outside_the_bundle(tmp_path, monkeypatch):
    outside = tmp_path / "outside"
    outside.mkdir()
    b = _bundle_copy(tmp_path, lambda d: d["files"].update({"extra.bin": "0" * 64}))
    (b / "extra.bin").symlink_to(outside / "secret.bin")
    assert not limits.path_inside(b, "extra.bin")
    assert limits.path_inside(b, "denoiser.onnx") and not limits.path_inside(b, "../outside")
    seen = []
    real_stat, real_lstat = os.stat, os.lstat

    def spy(fn):
        def inner(p, *a, **k):
            seen.append(os.fspath(p))
            return fn(p, *a, **k)
        return inner

    monkeypatch.setattr(os, "stat", spy(real_stat))
    monkeypatch.setattr(os, "lstat", spy(real_lstat))
    info = bundle_info(b)
    monkeypatch.undo()
    assert "symbolic link out" in info["integrity"] and info["files"]["extra.bin"] is None
    assert not [p for p in seen if str(outside) in p]
    assert len(info["id"]) == 64


# ------------------------------------------------------------------ CLI
def _cli(capsys, *args: str) -> tuple[int, list[str], str]:
    rc = main(list(args))
    out = capsys.readouterr()
    return rc, [ln for ln in out.err.splitlines() if ln.strip()], out.out


def test_info_shows_the_bundle_id_and_stylize_pins_it(tmp_path, capsys):
    rc, err, out = _cli(capsys, "info", str(BUNDLE))
    sha = load_bundle_manifest(BUNDLE).sha256
    assert rc == 0 and f"id         sha256 {sha}" in out
    rc, err, _ = _cli(capsys, "stylize", str(WUSON), "--bundle", str(BUNDLE), "--style", "old man",
                      "--expect-bundle-sha256", "0" * 64, "-o", str(tmp_path / "o.glb"))
    assert rc == 2 and len(err) == 1 and f"bundle id {sha} is not the expected" in err[0]
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.parametrize("args, match", [
    (["--style", "old\udcffman"], "not valid UTF-8"),
    (["--style", "old\x1b[31m man"], "control character"),
    (["--style", "walk", "--name", "a\nb"], "control character"),
    (["--style", "walk", "--name", "x\ud800"], "not valid UTF-8"),
    (["--style", "walk", "--name", "lin"], r"animation names \['lin_0'\] already exist"),
    (["--style", "walk", "--frames", "100000000"], "frames must be <="),
])
def test_stylize_bad_prompts_names_and_clashes_fail_before_sampling(tmp_path, capsys, monkeypatch, args, match):
    import motions_runtime.stylize as S

    src = _tiny_character(tmp_path)
    ch = tmp_path / "clash.glb"
    add_animations(src, ch, [read_gltf(src, fps=20).animations["lin"].replace(name="lin_0")])
    if "--frames" not in args:  # the real stylize checks frames before reading anything
        monkeypatch.setattr(S, "stylize", lambda *a, **k: (_ for _ in ()).throw(AssertionError("sampled")))
    rc, err, _ = _cli(capsys, "stylize", str(ch), *args, "--bundle", str(BUNDLE), "-o", str(tmp_path / "o.glb"))
    assert rc == 2 and len(err) == 1, err
    assert re.search(match, err[0]) and "\x1b" not in err[0]
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc refuses new files")
def test_unwritable_output_folder_fails_before_sampling(tmp_path, capsys, monkeypatch):
    import motions_runtime.stylize as S

    monkeypatch.setattr(S, "stylize", lambda *a, **k: (_ for _ in ()).throw(AssertionError("sampled")))
    rc, err, _ = _cli(capsys, "stylize", str(_tiny_character(tmp_path)), "--style", "walk", "-o", "/proc/x.glb")
    assert rc == 2 and len(err) == 1 and "cannot write the output there" in err[0]


def _fake_stylize(src: Path):
    m = read_gltf(src, fps=20).animations["lin"]
    return lambda *a, **k: [m.replace(name="s_0")]


def test_ctrl_c_exits_130_with_one_line(tmp_path, capsys, monkeypatch):
    import motions_runtime.stylize as S

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(S, "stylize", interrupted)
    rc, err, _ = _cli(capsys, "stylize", str(_tiny_character(tmp_path)), "--style", "walk", "-o",
                      str(tmp_path / "o.glb"))
    assert rc == 130 and err == ["motions-runtime: interrupted; no output written"]


@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or sys.platform == "win32", reason="POSIX signals")
def test_sigterm_while_writing_removes_the_temporary_file(tmp_path, capsys, monkeypatch):
    import pygltflib

    import motions_runtime.stylize as S

    src = _tiny_character(tmp_path)
    monkeypatch.setattr(S, "stylize", _fake_stylize(src))
    real = pygltflib.GLTF2.save_binary

    def killed_midway(self, path):
        Path(path).write_bytes(b"glTF partial")
        os.kill(os.getpid(), signal.SIGTERM)
        return real(self, path)

    monkeypatch.setattr(pygltflib.GLTF2, "save_binary", killed_midway)
    out = tmp_path / "out"
    out.mkdir()
    rc, err, _ = _cli(capsys, "stylize", str(src), "--style", "walk", "-o", str(out / "o.glb"))
    assert rc == 143 and err == ["motions-runtime: terminated; no output written"]
    assert list(out.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is not None


def test_oserror_at_output_is_one_line(tmp_path, capsys, monkeypatch):
    import pygltflib

    import motions_runtime.stylize as S

    src = _tiny_character(tmp_path)
    monkeypatch.setattr(S, "stylize", _fake_stylize(src))

    def disk_full(self, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pygltflib.GLTF2, "save_binary", disk_full)
    rc, err, _ = _cli(capsys, "stylize", str(src), "--style", "walk", "-o", str(tmp_path / "o.glb"))
    assert rc == 2 and len(err) == 1 and "No space left on device" in err[0]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp") or p.name == "o.glb"]


def test_data_root_lists_the_rest_and_reports_the_bad_file(tmp_path, capsys):
    root = tmp_path / "data"
    root.mkdir()
    shutil.copy(_tiny_character(tmp_path), root / "good.glb")
    (root / "bad.bvh").write_text(BVH_HEAD + "Frames: 1\nFrame Time: 1e-300\n0 0 0\n")
    (root / "worse.glb").write_bytes(b"glTF" + struct.pack("<II", 2, 30) + b"\xff" * 18)
    rc, err, out = _cli(capsys, "data", "--root", str(root))
    assert rc == 0 and "good.glb" in out and "2 clips in 1 files" in out
    assert len(err) == 2 and err[0].startswith("motions-runtime: skipped bad.bvh: Frame Time")
    assert err[1].startswith("motions-runtime: skipped worse.glb:")


def test_prompt_api_validates_text():
    from motions_runtime.prompt_encoding import Prompt

    for bad in ("a\x00b", "x\udcff", "y" * (limits.MAX_PROMPT_CHARS + 1)):
        with pytest.raises(MotionsError):
            Prompt.text(bad)
    assert Prompt.text("an old man, très lent").value == "an old man, très lent"


def test_gltf_key_spacing_below_rounding_gives_the_default_fps(tmp_path):
    """Fuzz case 1065: key times 2e-6 s apart rounded to a spacing of 0 (ZeroDivisionError)."""
    from motions_runtime.formats.gltf import animation as G

    class Raw:
        path = tmp_path / "x.glb"

        def accessor(self, i):
            return np.array([[0.0], [2e-6], [4e-6]])

    assert G._detect_fps(Raw(), [{"samplers": [{"input": 0}]}]) == G.DEFAULT_FPS


@pytest.mark.parametrize("edit", [
    _set("graphs.denoiser.inputs", [{"name": "x_s"}]),                 # fuzz case 3549: no "shape"
    _set("graphs.denoiser.outputs", [7]),
    _set("parity.denoiser", {"max_abs": {"a": 1}}),                    # fuzz case 3277: not a number
])
def test_info_shows_odd_informative_fields_without_a_traceback(tmp_path, capsys, edit):
    b = _bundle_copy(tmp_path, edit)
    rc = main(["info", str(b)])
    out = capsys.readouterr()
    assert rc in (0, 2)
    assert "Traceback" not in out.err and len(out.err.strip().splitlines()) <= 1


# ------------------------------------------------------------------ every limit before the allocation
@pytest.mark.parametrize("edit, match", [
    (_set("encoders.text_dim", "384"), "encoders.text_dim must be an integer"),
    (_set("encoders.sha256", None), "encoders.sha256 must be a sha256 hex digest"),
    (_set("encoders.sha256", "z" * 64), "encoders.sha256 must be a sha256 hex digest"),
    (lambda d: d["encoders"].pop("text_dim"), "encoders: missing key 'text_dim'"),
])
def test_manifest_encoders_section_is_checked(tmp_path, capsys, edit, match):
    _one_bundle_error(tmp_path, capsys, edit, match, shown=match)


@pytest.mark.parametrize("value", ["abc", "0", "-5", "1e6", "nan"])
def test_bad_limit_in_the_environment_is_one_line_error(value):
    import subprocess

    env = dict(os.environ, MOTIONS_MAX_TEXT_BYTES=value)
    r = subprocess.run([sys.executable, "-m", "motions_runtime.cli", "info", str(BUNDLE)], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip() == (f"motions-runtime: error: $MOTIONS_MAX_TEXT_BYTES={value!r} is not a positive "
                                f"integer (unset it for the default, {64 << 20})")


def test_limits_from_the_environment(monkeypatch):
    from motions_runtime.errors import SettingError

    monkeypatch.setenv("MOTIONS_MAX_SECONDS", "inf")
    with pytest.raises(SettingError, match=r"\$MOTIONS_MAX_SECONDS='inf' is not a positive number"):
        limits.env_limits()
    monkeypatch.setenv("MOTIONS_MAX_SECONDS", "2.5")
    monkeypatch.setenv("MOTIONS_MAX_JOINTS", " 12 ")
    monkeypatch.setenv("MOTIONS_MAX_FRAMES", "")  # empty: the default
    got = limits.env_limits()
    assert (got["MAX_SECONDS"], got["MAX_JOINTS"], got["MAX_FRAMES"]) == (2.5, 12, 1_000_000)


def _bvh_with_joints(n: int) -> str:
    return ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
            + "JOINT j{OFFSET 0 1 0}\n" * n + "}\nMOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0\n")


def test_bvh_joint_limit_stops_the_parser_where_it_is_passed(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_JOINTS", 50)
    p = tmp_path / "flood.bvh"
    p.write_text(_bvh_with_joints(200_000))  # 4.6 MB of joints
    with pytest.raises(FormatError, match=r"more than 50 joints and End Sites \(line 55\)") as e:
        read_bvh(p)  # line 55: the 51st joint (line 5 holds the root's CHANNELS): the rest is never held
    _one_line(e)
    p.write_text(_bvh_with_joints(49))
    assert read_bvh(p).skeleton.num_joints == 50


def test_bvh_data_far_beyond_the_declared_frames(tmp_path):
    p = tmp_path / "data.bvh"
    p.write_text(BVH_HEAD + "Frames: 2\nFrame Time: 0.0333\n" + "0 0 0\n" * 2 + "1 " * 100_000 + "\n")
    with pytest.raises(FormatError, match="holds more than 5 frames of 3 values but the header declares Frames: 2"):
        read_bvh(p)
    p.write_text(BVH_HEAD + "Frames: 2\nFrame Time: 0.0333\n" + "0 0 0\n" * 3)  # one frame more: kept as before
    assert read_bvh(p).num_frames == 2


def _npz(path: Path, members: dict[str, bytes]) -> Path:
    import zipfile

    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _bank_members(edit=None) -> dict[str, bytes]:
    """The shipped Wuson bank's .npy members, one header rewritten by ``edit(name, header)``
    (the data left as it is)."""
    import io
    import zipfile

    from numpy.lib import format as npf

    out = {}
    with zipfile.ZipFile(BUNDLE / "style_bank.npz") as zf:
        for name in zf.namelist():
            data = zf.read(name)
            if edit is not None:
                f = io.BytesIO(data)
                npf.read_magic(f)
                shape, fortran, dtype = npf.read_array_header_1_0(f)
                header = {"descr": npf.dtype_to_descr(dtype), "fortran_order": fortran, "shape": shape}
                if edit(name, header):
                    buf = io.BytesIO()
                    npf.write_array_header_1_0(buf, header)
                    data = buf.getvalue() + data[f.tell():]
            out[name] = data
    return out


def _header(name, key, value):
    def edit(n, h):
        if n == name:
            h[key] = value
            return True
    return edit


@pytest.mark.parametrize("edit, match", [
    (_header("proj.npy", "shape", (10 ** 9, 384)), r"proj declares shape \(1000000000, 384\)"),  # 1.5 TB
    (_header("label.npy", "shape", (60, 10 ** 7)), r"label declares shape"),
    (_header("mu.npy", "descr", "|O"), "mu must be 2-d floats, got 2-d object"),
    (_header("styles.npy", "descr", "<f4"), "styles must be 1-d text"),
    (_header("sigma.npy", "shape", (61, 64)), r"sigma declares shape \(61, 64\) of float32, more than the file"),
    (_header("sigma.npy", "shape", (59, 64)), r"proj has 60 rows but \{'sigma': 59\}"),
    (_header("f_p.npy", "shape", (60,)), "f_p must be 2-d floats, got 1-d"),
])
def test_style_bank_headers_are_checked_before_loading(tmp_path, monkeypatch, edit, match):
    from motions_runtime.style_bank import load_bank

    loads = []
    monkeypatch.setattr(np.lib.format, "read_array", lambda *a, **k: loads.append(1) or (_ for _ in ()).throw(
        AssertionError("an array was read")))
    p = _npz(tmp_path / "style_bank.npz", _bank_members(edit))
    with pytest.raises(BundleError, match=match) as e:
        load_bank(p)
    _one_line(e)
    assert not loads


def test_style_bank_entry_limit_and_missing_arrays(tmp_path, monkeypatch):
    from motions_runtime.style_bank import load_bank

    assert len(load_bank(BUNDLE / "style_bank.npz").styles) == 60
    monkeypatch.setattr(limits, "MAX_BANK_ENTRIES", 59)
    with pytest.raises(BundleError, match=r"60 entries is outside 1..59 \(\$MOTIONS_MAX_BANK_ENTRIES\)"):
        load_bank(BUNDLE / "style_bank.npz")
    members = _bank_members()
    del members["mu.npy"]
    with pytest.raises(BundleError, match=r"missing arrays \['mu'\]"):
        load_bank(_npz(tmp_path / "b.npz", members))
    (tmp_path / "c.npz").write_bytes((BUNDLE / "style_bank.npz").read_bytes()[:5000])
    with pytest.raises(BundleError, match="cannot read the style bank") as e:
        load_bank(tmp_path / "c.npz")
    _one_line(e)


def _png_bytes(w: int, h: int, mode: str = "RGB") -> bytes:
    import io

    from PIL import Image

    rng = np.random.default_rng(0)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, (h, w, len(mode)), dtype=np.uint8), mode).save(buf, "PNG")
    return buf.getvalue()


def test_truncated_png_is_refused(tmp_path):
    pytest.importorskip("PIL")
    data = _png_bytes(64, 48)
    assert data.endswith(b"IEND\xaeB`\x82")
    p = tmp_path / "cut.png"
    for cut in (12, 4, 40, len(data) // 2):  # no IEND (Pillow decodes that one), a cut IEND, cut IDAT
        p.write_bytes(data[:-cut])
        with pytest.raises(PromptError, match="cut.png: cannot read image") as e:
            load_image(p)
        _one_line(e)
    p.write_bytes(data)
    assert load_image(p).shape == (224, 224, 3)


def test_huge_image_header_speaks_before_pillow(tmp_path, recwarn):
    pytest.importorskip("PIL")
    import warnings

    p = tmp_path / "bomb.png"
    p.write_bytes(_png_header(10000, 9500))  # 95 M pixels: over Pillow's own warning limit (89 M)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a DecompressionBombWarning would be raised here
        with pytest.raises(PromptError) as e:
            load_image(p)
    assert str(e.value) == f"{p}: image of 10000 x 9500 pixels is outside 1..{limits.MAX_IMAGE_PIXELS} pixels " \
                           f"(docs/reliability.md)"


def test_large_image_is_shrunk_before_it_becomes_floats(tmp_path):
    """A 2400 x 1800 image is box-reduced (factor 3) before the float conversion; the
    prompt it gives differs from the full-resolution path by little."""
    pytest.importorskip("PIL")
    from PIL import Image

    from motions_runtime.prompts import CROP_FRACTION, _reduce_factor, prepare_image

    assert _reduce_factor((2400, 1800), CROP_FRACTION) == 3 and _reduce_factor((640, 480), CROP_FRACTION) == 1
    y, x = np.mgrid[0:1800, 0:2400]
    a = np.stack([x * 255 // 2400, y * 255 // 1800, (x + y) % 256], -1).astype(np.uint8)
    p = tmp_path / "large.png"
    Image.fromarray(a).save(p)
    got, full = load_image(p), prepare_image(a)
    assert got.shape == full.shape == (224, 224, 3)
    assert np.abs(got - full).mean() < 0.01


@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or sys.platform == "win32", reason="POSIX signals")
def test_signal_as_the_temporary_file_is_created_leaves_nothing(tmp_path, monkeypatch):
    """SIGTERM (here: the exception its handler raises) the instant ``os.open`` has made
    the temporary file, before ``atomic_path`` has the descriptor: the file is removed."""
    from motions_runtime import fileio

    real_open = os.open

    def open_then_signal(path, flags, mode=0o777):
        os.close(real_open(path, flags, mode))
        raise KeyboardInterrupt

    monkeypatch.setattr(fileio.os, "open", open_then_signal)
    with pytest.raises(KeyboardInterrupt):
        fileio.atomic_write_bytes(tmp_path / "out.glb", b"glTF")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not os.path.exists("/dev/null") or sys.platform == "win32", reason="POSIX devices")
def test_output_through_a_symlink_to_a_device_gets_the_umask_mode(tmp_path):
    from motions_runtime.fileio import atomic_write_bytes

    link = tmp_path / "out.glb"
    link.symlink_to("/dev/null")
    old = os.umask(0o022)
    try:
        atomic_write_bytes(link, b"glTF")
    finally:
        os.umask(old)
    assert not link.is_symlink() and link.read_bytes() == b"glTF"
    assert link.stat().st_mode & 0o777 == 0o644  # not /dev/null's 0666
    assert Path("/dev/null").is_char_device()


def test_output_names_up_to_the_file_system_limit(tmp_path, capsys, monkeypatch):
    import motions_runtime.stylize as S
    from motions_runtime.fileio import atomic_write_bytes, check_writable

    for n in (251, 255):
        p = tmp_path / ("a" * (n - 4) + ".glb")
        check_writable(p)
        atomic_write_bytes(p, b"glTF")
        assert p.read_bytes() == b"glTF"
    assert sorted(len(q.name) for q in tmp_path.iterdir()) == [251, 255]
    src = _tiny_character(tmp_path)
    out, _ = S.check_outputs_writable(src, tmp_path / ("d" * 251 + ".glb"), None, ["x_0"])  # before sampling
    assert len(out.name) == 255 and not out.exists()
    with pytest.raises(OSError, match="256 bytes long"):
        check_writable(tmp_path / ("b" * 252 + ".glb"))
    monkeypatch.setattr(S, "stylize", lambda *a, **k: (_ for _ in ()).throw(AssertionError("sampled")))
    rc, err, _ = _cli(capsys, "stylize", str(src), "--style", "walk", "-o", str(tmp_path / ("c" * 252 + ".glb")))
    assert rc == 2 and len(err) == 1 and "File name too long" in err[0]


# ------------------------------------------------------------------ no file rides along
def _gltf_with_external_buffer(tmp_path: Path, uri: str = "char.bin", glb: bool = False) -> Path:
    """The tiny character as a .gltf (or a .glb) whose buffer 0 is the file ``uri`` beside it."""
    doc, blob = _glb(_tiny_character(tmp_path))
    folder = tmp_path / "char"
    target = folder / urllib.parse.unquote(uri)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(blob)
    doc = dict(doc, buffers=[{"uri": uri, "byteLength": len(blob)}])
    if glb:
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        p = folder / "char.glb"
        p.write_bytes(b"glTF" + struct.pack("<II", 2, 20 + len(js)) + struct.pack("<I", len(js)) + b"JSON" + js)
        return p
    p = folder / "char.gltf"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize("uri, match", [
    (".secret.bin", "names a hidden file or a file in a hidden folder"),
    (".cache/x.bin", "names a hidden file or a file in a hidden folder"),
    ("sub/%2Essh/key.bin", "names a hidden file or a file in a hidden folder"),
    ("notes.txt", "does not end with .bin"),
    ("char.bin.json", "does not end with .bin"),
])
def test_gltf_reads_only_its_resources(tmp_path, uri, match):
    p = _gltf_with_external_buffer(tmp_path, uri)
    with pytest.raises(FormatError, match=f"buffer 0: uri .* {match}") as e:
        read_gltf(p, fps=20)
    _one_line(e)


def test_gltf_image_uris_need_an_image_extension(tmp_path):
    p = _gltf_with_external_buffer(tmp_path)
    doc = json.loads(p.read_text())
    for uri, ok in (("skin.PNG", True), ("t/skin.ktx2", True), ("skin.bin", False), ("id_rsa", False),
                    (".hidden.png", False)):
        p.write_text(json.dumps(dict(doc, images=[{"uri": uri}])))
        if ok:
            assert read_gltf(p, fps=20).skeleton.num_joints == 4
        else:
            with pytest.raises(FormatError, match="image 0: uri"):
                read_gltf(p, fps=20)


def test_external_files_are_recorded_and_logged(tmp_path, caplog):
    from motions_runtime.formats.gltf.container import external_files

    p = _gltf_with_external_buffer(tmp_path)
    with caplog.at_level("INFO", logger="motions_runtime.formats.gltf"), external_files() as ext:
        read_gltf(p, fps=20)
        read_gltf(p, fps=20)
    assert ext.read == [(p.parent / "char.bin").resolve()]  # once, though read twice
    assert f"read the external file {(p.parent / 'char.bin').resolve()} (buffer 0)" in caplog.text


def test_glb_reads_no_external_file_unless_allowed(tmp_path):
    from motions_runtime.formats.gltf.container import _load, external_files

    p = _gltf_with_external_buffer(tmp_path, glb=True)
    with pytest.raises(FormatError, match=r"buffer 0: uri 'char.bin' names an external file, which a .glb does not "
                                          r"read") as e:
        read_gltf(p, fps=20)
    _one_line(e)
    assert len(_load(p, allow_external=True).buffers[0]) > 0
    with external_files(allow_glb=True) as ext:
        assert read_gltf(p, fps=20).skeleton.num_joints == 4
    assert ext.read == [(p.parent / "char.bin").resolve()]


def test_stylize_lists_the_external_files_it_read(tmp_path, capsys, monkeypatch):
    import motions_runtime.stylize as S

    gltf = _gltf_with_external_buffer(tmp_path)
    monkeypatch.setattr(S, "stylize", _fake_stylize(gltf))
    rc, err, out = _cli(capsys, "stylize", str(gltf), "--style", "walk", "-o", str(tmp_path / "o.glb"))
    assert rc == 0, err
    assert f"read external file {(gltf.parent / 'char.bin').resolve()}" in out.splitlines()
    (tmp_path / "g").mkdir()
    glb = _gltf_with_external_buffer(tmp_path / "g", glb=True)
    rc, err, _ = _cli(capsys, "stylize", str(glb), "--style", "walk", "-o", str(tmp_path / "g.glb"))
    assert rc == 2 and len(err) == 1 and "which a .glb does not read" in err[0]
    assert not (tmp_path / "g.glb").exists()
    rc, err, out = _cli(capsys, "stylize", str(glb), "--allow-external", "--style", "walk", "-o",
                        str(tmp_path / "g.glb"))
    assert rc == 0, err
    assert f"read external file {(glb.parent / 'char.bin').resolve()}" in out.splitlines()


# ------------------------------------------------------------------ the environment, signals (fuzzer kinds env, signal)
def _fresh_limits(monkeypatch):
    """Forget the limits read from the environment, so the next use reads it again."""
    for name in limits._FROM_ENV:
        monkeypatch.delattr(limits, name, raising=False)


def test_bad_limit_is_not_swallowed_as_an_unreadable_bundle(monkeypatch):
    """fuzzer (env): find_bundle reported every bundle "unreadable" for MOTIONS_MAX_JOINTS=1e-300."""
    from motions_runtime.errors import SettingError
    from motions_runtime.stylize import find_bundle

    sk = read_gltf(WUSON).skeleton
    _fresh_limits(monkeypatch)
    monkeypatch.setenv("MOTIONS_MAX_JOINTS", "1e-300")
    with pytest.raises(SettingError, match=r"\$MOTIONS_MAX_JOINTS='1e-300'"):
        find_bundle(sk, WUSON.name)


def test_errors_under_environment_settings_name_them(tmp_path, capsys, monkeypatch):
    """fuzzer (env): a missing $MOTIONS_DATA, and a refusal by a limit set to 2, named no variable."""
    monkeypatch.setenv("MOTIONS_DATA", str(tmp_path / "missing"))
    rc, err, _ = _cli(capsys, "data")
    assert rc == 2 and len(err) == 1 and "data folder not found ($MOTIONS_DATA)" in err[0]
    monkeypatch.setenv("MOTIONS_DATA", str(tmp_path / ("n" * 300)))  # too long a name: OSError before
    rc, err, _ = _cli(capsys, "data")
    assert rc == 2 and len(err) == 1 and "($MOTIONS_DATA)" in err[0]
    monkeypatch.delenv("MOTIONS_DATA")
    src = _tiny_character(tmp_path)
    _fresh_limits(monkeypatch)
    monkeypatch.setenv("MOTIONS_MAX_JOINTS", "2")
    rc, err, _ = _cli(capsys, "stylize", str(src), "--style", "walk", "-o", str(tmp_path / "o.glb"))
    assert rc == 2 and len(err) == 1 and err[0].endswith("(environment: $MOTIONS_MAX_JOINTS='2')"), err
    from motions_runtime import paths

    monkeypatch.setenv("MOTIONS_MODELS", str(tmp_path / ("m" * 300)))
    assert all(len(p.name) < 300 for p in paths.bundle_dirs())  # no OSError from is_dir
    (tmp_path / "loop").symlink_to("loop")
    monkeypatch.setenv("MOTIONS_ENCODERS", str(tmp_path / "loop"))
    assert tmp_path / "loop" not in paths.encoders_dirs()  # no RuntimeError from resolve


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="non-UTF-8 file names")
def test_data_folder_with_a_non_utf8_name_is_listed(tmp_path):
    """fuzzer (env): printing a $MOTIONS_DATA path that is not UTF-8 raised UnicodeEncodeError."""
    import subprocess

    root = Path(os.fsdecode(os.fsencode(str(tmp_path)) + b"/data-\xff"))
    root.mkdir()
    (root / "one.bvh").write_text(BVH_HEAD + "Frames: 2\nFrame Time: 0.0333\n0 0 0\n0 0 0\n")
    env = dict(os.environb) | {b"MOTIONS_DATA": os.fsencode(str(root)),
                               b"PYTHONIOENCODING": b"utf-8"}
    r = subprocess.run([sys.executable, "-m", "motions_runtime.cli", "data"], env=env, capture_output=True, timeout=120)
    assert r.returncode == 0 and b"Traceback" not in r.stderr, r.stderr
    assert b"data-\xff" in r.stdout and b"1 clips in 1 files" in r.stdout


@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or sys.platform == "win32", reason="POSIX signals")
def test_signal_right_after_the_rename_leaves_no_output(tmp_path, capsys, monkeypatch):
    """fuzzer (signal): Ctrl-C the instant the output was renamed into place said "no output
    written" and left the whole out.glb; write_outputs now removes the file it was writing."""
    from motions_runtime import fileio
    import motions_runtime.stylize as S

    src = _tiny_character(tmp_path)
    monkeypatch.setattr(S, "stylize", _fake_stylize(src))
    real = os.replace

    def replaced_then_interrupted(a, b):
        real(a, b)
        if str(b).endswith("o.glb"):
            raise KeyboardInterrupt

    monkeypatch.setattr(fileio.os, "replace", replaced_then_interrupted)
    out = tmp_path / "out"
    out.mkdir()
    rc, err, _ = _cli(capsys, "stylize", str(src), "--style", "walk", "-o", str(out / "o.glb"), "--bvh",
                      str(out / "o.bvh"))
    assert rc == 130 and err == ["motions-runtime: interrupted; no output written"]
    assert list(out.iterdir()) == []


def test_ctrl_c_while_the_command_is_set_up_is_one_line(capsys, monkeypatch):
    """fuzzer (signal): SIGINT while the arguments were parsed was a KeyboardInterrupt traceback."""
    import motions_runtime.cli as C

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(C, "_parser", interrupted)
    rc, err, _ = _cli(capsys, "info", str(BUNDLE))
    assert rc == 130 and err == ["motions-runtime: interrupted; no output written"]
