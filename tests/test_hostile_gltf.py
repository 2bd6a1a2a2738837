"""Hostile glTF files: external uris stay inside the character's folder, and no
byte from outside it reaches the output."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from motions_runtime.errors import FormatError
from motions_runtime.formats.gltf import add_animations, read_gltf
from test_gltf import _glb, _tiny_character, _write_glb

SECRET = b"TOP-SECRET-0123456789abcdef" * 8


def _ext_character(tmp_path: Path, uri: str, *, byte_length: int | None = None) -> tuple[Path, bytes]:
    """A .gltf in ``tmp_path/char`` whose one buffer has ``uri``; a secret file lies in
    ``tmp_path/outside``. Returns the .gltf and its real buffer bytes."""
    src = _tiny_character(tmp_path)
    doc, blob = _glb(src)
    char = tmp_path / "char"
    char.mkdir(exist_ok=True)
    (tmp_path / "outside").mkdir(exist_ok=True)
    (tmp_path / "outside" / "secret.bin").write_bytes(blob + SECRET)
    doc = dict(doc, buffers=[{"uri": uri, "byteLength": len(blob) if byte_length is None else byte_length}])
    path = char / "hostile.gltf"
    path.write_text(json.dumps(doc))
    return path, blob


def _refused(path: Path, out: Path, match: str) -> None:
    with pytest.raises(FormatError, match=match) as e:
        read_gltf(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(FormatError, match=match):
        add_animations(path, out, [read_gltf(_tiny_character(out.parent)).animations["lin"].replace(name="x")])
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("uri, match", [
    ("/etc/passwd", "leaves the character's folder"),
    ("{secret}", "leaves the character's folder"),
    ("../outside/secret.bin", "leaves the character's folder"),
    ("..%2Foutside%2Fsecret.bin", "leaves the character's folder"),
    ("sub/../../outside/secret.bin", "leaves the character's folder"),
    ("..\\outside\\secret.bin", "leaves the character's folder"),
    ("file:///etc/passwd", "not a relative path"),
    ("C:/Windows/win.ini", "not a relative path"),
    ("/dev/zero", "leaves the character's folder"),
    ("a%00b.bin", "control characters"),
])
def test_uri_outside_the_folder_is_refused(tmp_path, uri, match):
    path, _ = _ext_character(tmp_path, uri.format(secret=tmp_path / "outside" / "secret.bin"))
    _refused(path, tmp_path / "out.glb", match)


@pytest.mark.skipif(sys.platform == "win32", reason="symlinks and FIFOs")
def test_symlinks_out_fifos_devices_and_folders_are_refused(tmp_path):
    path, blob = _ext_character(tmp_path, "link.bin")
    (path.parent / "link.bin").symlink_to(tmp_path / "outside" / "secret.bin")
    _refused(path, tmp_path / "out.glb", "symbolic link out")
    # a symlinked folder out of the character's folder
    (path.parent / "sub").symlink_to(tmp_path / "outside", target_is_directory=True)
    path.write_text(json.dumps(dict(json.loads(path.read_text()), buffers=[{"uri": "sub/secret.bin", "byteLength": len(blob)}])))
    _refused(path, tmp_path / "out.glb", "symbolic link out")
    # a symlink to a device, a FIFO (would block a plain open), a folder: not regular files
    for name, make in (("zero.bin", lambda p: p.symlink_to("/dev/zero")), ("pipe.bin", os.mkfifo),
                       ("dir.bin", os.mkdir)):
        make(path.parent / name)
        path.write_text(json.dumps(dict(json.loads(path.read_text()), buffers=[{"uri": name, "byteLength": len(blob)}])))
        _refused(path, tmp_path / "out.glb", "symbolic link out" if name == "zero.bin" else "not a regular file")


def test_inside_the_folder_is_read_and_at_most_byte_length(tmp_path):
    # the buffer file holds more than byteLength: the extra (secret) bytes never reach the output
    path, blob = _ext_character(tmp_path, "data/buf.bin")
    (path.parent / "data").mkdir()
    (path.parent / "data" / "buf.bin").write_bytes(blob + SECRET)
    if sys.platform != "win32":  # a symlink that stays inside the folder is fine
        (path.parent / "same.bin").symlink_to(path.parent / "data" / "buf.bin")
    ref = read_gltf(_tiny_character(tmp_path), fps=20).animations["lin"]
    for uri in ("data/buf.bin", "./data/buf.bin", "data%2Fbuf.bin") + (("same.bin",) if sys.platform != "win32" else ()):
        path.write_text(json.dumps(dict(json.loads(path.read_text()), buffers=[{"uri": uri, "byteLength": len(blob)}])))
        c = read_gltf(path, fps=20)
        assert (c.animations["lin"].local_rot == ref.local_rot).all()
        out = add_animations(path, tmp_path / "out.glb", [ref.replace(name="again")])
        assert SECRET[:16] not in out.read_bytes()
        out.unlink()


def test_image_uris_are_confined_too(tmp_path):
    src = _tiny_character(tmp_path)
    doc, blob = _glb(src)
    for uri, match in (("/etc/passwd", "leaves"), ("../x.png", "leaves"), ("http://example.com/a.png", "not a relative")):
        p = tmp_path / "img.glb"
        _write_glb(p, dict(doc, images=[{"uri": uri}]), blob)
        with pytest.raises(FormatError, match=f"image 0: uri .*{match}"):
            read_gltf(p)
