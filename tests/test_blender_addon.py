"""The Blender add-on (clients/blender/, docs/blender.md).

Without Blender: the armature ⇄ runtime conversion on the Wuson with bone frames that are
not the glTF node frames (as Blender's importer makes them), and the add-on's stylize path
against the runtime's ``stylize`` of the original file. With ``blender`` on PATH
(Debian: ``apt-get install blender``; skipped otherwise): the add-on installed from a zip
in ``blender -b``, the Wuson imported by Blender's glTF importer, ``bpy.ops.motions.stylize``
with the runtime's x_T, and the new action as Blender evaluates it compared with the
runtime's clip.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

from motions_runtime import rotations as rot
from motions_runtime.formats.character import load_character
from motions_runtime.kinematics import fk_matrices
from motions_runtime.prompt_encoding import Prompt
from motions_runtime.stylize import stylize

ROOT = Path(__file__).resolve().parent.parent
ADDON = ROOT / "clients" / "blender"
WUSON = ROOT / "data" / "characters" / "wuson" / "Testwuson.glb"
PROMPT, SEED, ALPHA = "old man", 7, 0.8


def _addon():
    """clients/blender imported as ``motions_blender`` (its numpy modules need no bpy)."""
    if "motions_blender" not in sys.modules:
        spec = importlib.util.spec_from_file_location("motions_blender", ADDON / "__init__.py",
                                                      submodule_search_locations=[str(ADDON)])
        mod = importlib.util.module_from_spec(spec)
        sys.modules["motions_blender"] = mod
        spec.loader.exec_module(mod)
    from motions_blender import bridge, convert

    return convert, bridge


@pytest.fixture(scope="module")
def wuson():
    return load_character(WUSON)


def _as_blender(cv, g: np.ndarray, corr: np.ndarray) -> np.ndarray:
    """Node matrices (..., J, 4, 4) in root space → Blender bone matrices (armature
    space, Z-up) whose frames are the node frames times ``corr`` (J, 3, 3)."""
    out = np.zeros(g.shape)
    out[..., :3, :3] = cv.AXIS.T @ g[..., :3, :3] @ corr
    out[..., :3, 3] = g[..., :3, 3] @ cv.AXIS
    out[..., 3, 3] = 1.0
    return out


def _simulated_armature(cv, sk, seed: int = 0):
    """The Wuson as Blender would hold it: bones in a shuffled order, each bone frame
    turned by a random rotation from its node frame. Returns (rest, order, corrections)."""
    rng = np.random.default_rng(seed)
    corr = rot.q_to_r(rot.q_normalize(rng.standard_normal((sk.num_joints, 4))))
    m = _as_blender(cv, fk_matrices(sk, sk.rest_rot[None], sk.offsets[0][None], world=False)[0], corr)
    perm = rng.permutation(sk.num_joints)
    rest = cv.ArmatureRest(tuple(sk.names[i] for i in perm),
                           tuple(None if sk.parents[i] < 0 else sk.names[sk.parents[i]] for i in perm),
                           m[perm], cv._AXIS4.T @ sk.base @ cv._AXIS4)
    return rest, perm, corr


def _chain(rest, rotation_wxyz: np.ndarray, location: np.ndarray) -> np.ndarray:
    """Blender's posed bone matrices from pose channels: ``P_b = P_parent @ L_b @ basis_b``
    (``L_b`` the rest matrix relative to the parent's), (F, J, 4, 4) in ``rest`` order."""
    f, j = rotation_wxyz.shape[:2]
    index = {n: i for i, n in enumerate(rest.names)}
    out = np.zeros((f, j, 4, 4))
    done: set[int] = set()
    while len(done) < j:
        for b in range(j):
            p = rest.parents[b]
            if b in done or (p is not None and index[p] not in done):
                continue
            basis = np.zeros((f, 4, 4))
            basis[:, :3, :3] = rot.q_to_r(rotation_wxyz[:, b][:, [1, 2, 3, 0]])
            basis[:, :3, 3] = location[:, b]
            basis[:, 3, 3] = 1.0
            m = rest.matrix_local[b]
            out[:, b] = m @ basis if p is None else out[:, index[p]] @ np.linalg.inv(rest.matrix_local[index[p]]) @ m @ basis
            done.add(b)
    return out


def test_armature_round_trip_in_the_bundle_frames(wuson):
    cv, _ = _addon()
    sk, clip = wuson.skeleton, wuson.animations["Wuson_Walk"]
    rest, perm, corr = _simulated_armature(cv, sk)
    rig = cv.rig_from_armature(rest, frames=sk)
    assert rig.skeleton.names == sk.names
    assert np.allclose(rig.skeleton.offsets, sk.offsets, atol=1e-12)
    assert np.allclose(rot.q_to_r(rig.skeleton.rest_rot), rot.q_to_r(sk.rest_rot), atol=1e-12)
    assert np.allclose(rig.skeleton.base, sk.base, atol=1e-12)
    pose = _as_blender(cv, fk_matrices(sk, clip.local_rot, clip.root_pos, world=False), corr)[:, perm]
    back = cv.motion_from_pose(rig, pose, clip.fps)
    assert np.allclose(rot.q_to_r(back.local_rot), rot.q_to_r(clip.local_rot), atol=1e-10)
    assert np.allclose(back.root_pos, clip.root_pos, atol=1e-10)
    q, loc = cv.pose_basis(rig, clip)  # and Blender's channels rebuild the same posed bones
    assert np.allclose(_chain(rest, q, loc), pose, atol=1e-10)
    own = cv.rig_from_armature(rest)  # without a bundle: the bones' own frames, same world pose
    mine = cv.motion_from_pose(own, pose, clip.fps)
    take = [sk.index(n) for n in own.skeleton.names]
    assert np.allclose(mine.positions(), clip.positions()[:, take], atol=1e-10)


def test_addon_stylize_matches_the_runtime(wuson):
    cv, bridge = _addon()
    sk, clip = wuson.skeleton, wuson.animations["Wuson_Walk"]
    rest, perm, corr = _simulated_armature(cv, sk, seed=1)
    pose = _as_blender(cv, fk_matrices(sk, clip.local_rot, clip.root_pos, world=False), corr)[:, perm]
    res = bridge.stylize_armature(rest, pose, clip.fps, bridge.prompt_of(PROMPT), clip_name="Wuson_Walk",
                                  variations=2, seed=SEED, alpha=ALPHA, frames=40)
    ref = stylize(WUSON, None, Prompt.text(PROMPT), variations=2, seed=SEED, alpha=ALPHA, frames=40)
    assert res.engine.startswith("engine: diffusion (trained bundle wuson-walk")
    assert [c.name for c in res.clips] == [m.name for m in ref] == ["stylized_old_man_0", "stylized_old_man_1"]
    for c, m in zip(res.clips, ref):
        want = _as_blender(cv, fk_matrices(sk, m.local_rot, m.root_pos, world=False, local_pos=m.local_translations()),
                           corr)[:, perm]
        assert c.fps == m.fps
        assert np.abs(_chain(rest, c.rotation, c.location) - want).max() < 1e-9


# --------------------------------------------------------------------------- in Blender
SCRIPT = r'''
import json, sys, time
import addon_utils, bpy
args = json.loads(sys.argv[sys.argv.index("--") + 1])
bpy.ops.preferences.addon_install(filepath=args["zip"])
bpy.ops.preferences.addon_enable(module="motions_blender")
prefs = bpy.context.preferences.addons["motions_blender"].preferences
prefs.site_packages, prefs.checkout = args["site_packages"], args["checkout"]
import motions_blender.deps as deps
deps.activate(prefs.site_packages, prefs.checkout)  # numpy for Blender's glTF importer too
for o in list(bpy.data.objects):  # the default cube, camera and light
    bpy.data.objects.remove(o)
bpy.ops.import_scene.gltf(filepath=args["glb"])
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
# the file animates the node above the skeleton a little, which the runtime keeps at rest:
# the same here (object channels dropped, the object at the file's rest transform)
src = bpy.data.actions[args["action"]]
for fc in [fc for fc in src.fcurves if not fc.data_path.startswith("pose.")]:
    src.fcurves.remove(fc)
import mathutils
arm.animation_data.action = src
arm.matrix_world = mathutils.Matrix(args["matrix_world"])
def rest_of(o):
    return [[b.name, b.parent.name if b.parent else None, [list(r) for r in b.matrix_local]] for b in o.data.bones]
before, actions = rest_of(arm), {a.name for a in bpy.data.actions}
t = time.perf_counter()
r = bpy.ops.motions.stylize(armature=arm.name, action=args["action"], prompt=args["prompt"], alpha=args["alpha"],
                            seed=args["seed"], noise_path=args["noise"])
took = time.perf_counter() - t
act = arm.animation_data.action
fc = act.fcurves[0]
keys = [k.co[0] for k in fc.keyframe_points]
scene, world = bpy.context.scene, []
for f in keys:
    scene.frame_set(int(f), subframe=f - int(f))
    world.append([[list(r) for r in pb.matrix] for pb in (arm.pose.bones[b.name] for b in arm.data.bones)])
json.dump({"result": sorted(r), "seconds": took, "new_actions": sorted({a.name for a in bpy.data.actions} - actions),
           "action": act.name, "rest_before": before, "rest_after": rest_of(arm), "keys": keys,
           "world_rest": [[list(r) for r in b.matrix_local] for b in arm.data.bones],
           "world": world, "names": [b.name for b in arm.data.bones], "fps": scene.render.fps / scene.render.fps_base},
          open(args["out"], "w"))
'''


def _zip_addon(dst: Path) -> Path:
    """The installable zip: clients/blender/*.py under ``motions_blender/``."""
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(ADDON.glob("*.py")):
            z.write(p, f"motions_blender/{p.name}")
    return dst


@pytest.mark.skipif(shutil.which("blender") is None, reason="blender is not installed (Debian: apt-get install blender)")
def test_blender_stylize_action(tmp_path, wuson):
    cv, _ = _addon()
    v = subprocess.run(["blender", "-b", "--factory-startup", "--python-expr",
                        "import sys; print('PYTHON', *sys.version_info[:2])"], capture_output=True, text=True, timeout=60)
    theirs = next((ln.split()[1:] for ln in v.stdout.splitlines() if ln.startswith("PYTHON ")), None)
    if theirs != [str(x) for x in sys.version_info[:2]]:
        pytest.skip(f"Blender's Python is {'.'.join(theirs or ['?'])}, this venv's {sys.version_info[0]}.{sys.version_info[1]}: "
                    f"the venv's packages cannot serve it")
    noise: list[np.ndarray] = []
    ref = stylize(WUSON, None, Prompt.text(PROMPT), seed=SEED, alpha=ALPHA, on_noise=noise.append)[0]
    np.save(tmp_path / "x_t.npy", noise[0])
    args = {"zip": str(_zip_addon(tmp_path / "motions_blender.zip")), "glb": str(WUSON), "action": "Wuson_Walk_Root",
            "prompt": PROMPT, "alpha": ALPHA, "seed": SEED, "noise": str(tmp_path / "x_t.npy"),
            "matrix_world": (cv._AXIS4.T @ wuson.skeleton.base @ cv._AXIS4).tolist(),
            "site_packages": sysconfig.get_paths()["purelib"], "checkout": str(ROOT), "out": str(tmp_path / "out.json")}
    env = {**os.environ, "BLENDER_USER_CONFIG": str(tmp_path / "config"), "BLENDER_USER_SCRIPTS": str(tmp_path / "scripts")}
    (tmp_path / "script.py").write_text(SCRIPT, encoding="utf-8")
    r = subprocess.run(["blender", "-b", "--factory-startup", "--python-exit-code", "1", "--python",
                        str(tmp_path / "script.py"), "--", json.dumps(args)], capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["result"] == ["FINISHED"]
    assert out["action"] == "stylized_old_man_0" and out["new_actions"] == ["stylized_old_man_0"]
    assert out["rest_after"] == out["rest_before"]  # bone names, parents and rest matrices untouched
    # posed and rest bone matrices in armature space (Z-up): the add-on writes bone channels,
    # the object's own transform (animated in the file, ignored by the runtime) is the user's
    world, world_rest = np.array(out["world"]), np.array(out["world_rest"])  # (F, J, 4, 4), (J, 4, 4)
    assert world.shape[0] == ref.num_frames
    assert np.allclose(np.diff(out["keys"]), out["fps"] / ref.fps, atol=1e-4)
    # positions: Blender's evaluated bone heads against the runtime's FK in the skeleton's
    # root space (glTF axes), metres
    take = [ref.skeleton.index(n) for n in out["names"]]
    pos = world[..., :3, 3] @ cv.AXIS.T
    assert np.abs(pos - ref.positions(world=False)[:, take]).max() < 1e-4
    # local rotations: Blender's bone frames turned into the file's node frames by the
    # constant rest-pose correction C_b = N_rest⁻¹ · B_rest, then made local
    sk = ref.skeleton
    q_rest = fk_matrices(sk, sk.rest_rot[None], sk.offsets[0][None], world=False)[0, :, :3, :3]
    unit = lambda m: m / np.linalg.norm(m, axis=-2, keepdims=True)
    n_rest = q_rest[take]
    corr = np.swapaxes(n_rest, -1, -2) @ (cv.AXIS @ unit(world_rest[:, :3, :3]))
    node = np.zeros((world.shape[0], sk.num_joints, 3, 3))
    node[:, take] = cv.AXIS @ unit(world[..., :3, :3]) @ np.swapaxes(corr, -1, -2)
    local = np.stack([node[:, i] if p < 0 else np.swapaxes(node[:, p], -1, -2) @ node[:, i]
                      for i, p in enumerate(sk.parents)], 1)
    err = np.abs(local - rot.q_to_r(ref.local_rot)).max()
    assert err < 1e-4, err
