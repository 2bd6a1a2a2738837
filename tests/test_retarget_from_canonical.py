"""Retargeting canonical motion onto character skeletons (the SinMDM baseline's style motion):
a human round trip through the 0 A.D. spearman, and real walks on Wuson, the horse
and the chicken whose legs must move, alternate and stay on the ground."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared
from motions_runtime.canonical import canonical_skeleton
from motions_runtime.errors import SkeletonError
from motions_runtime.formats import load_motions
from motions_runtime.motion import Motion
from motions_runtime.retarget import (
    FOOT_JOINTS,
    auto_joint_map,
    rest_facing,
    retarget_from_canonical,
    retarget_to_canonical,
    source_leg_length,
)
from motions_runtime.skeleton import Skeleton

CHARACTERS = {
    "spearman": ("zeroad", "human_male_spearman.glb"),
    "wuson": ("wuson", "Testwuson.glb"),
    "horse": ("zeroad", "horse.glb"),
    "chicken": ("zeroad", "chicken.glb"),
}
LIMBS = [(f"{s}_{a}", f"{s}_{b}") for s in "lr"
         for a, b in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "wrist"))]


@pytest.fixture(scope="module")
def walk() -> Motion:
    from motions_runtime.formats.deepmimic import read_deepmimic

    return retarget_to_canonical(read_deepmimic(shared("human", "deepmimic", "humanoid3d_walk.txt")))


@pytest.fixture(scope="module")
def skeletons() -> dict[str, Skeleton]:
    out = {}
    for key, (folder, name) in CHARACTERS.items():
        out[key] = next(iter(load_motions(shared("characters", folder, name)).values())).skeleton
    return out


def _rest(sk: Skeleton, frames: int = 4) -> Motion:
    return Motion(sk, np.tile(sk.rest_rot, (frames, 1, 1)), np.tile(sk.offsets[0], (frames, 1)), 30.0, "rest")


def _bone_dirs(m: Motion, jm: dict[str, str]) -> np.ndarray:
    """Unit limb bone directions (F, 8, 3) in world coordinates."""
    sk, p = m.skeleton, m.positions()
    d = np.stack([p[:, sk.index(jm[b])] - p[:, sk.index(jm[a])] for a, b in LIMBS], axis=1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _unmapped(sk: Skeleton, jm: dict[str, str]) -> list[int]:
    mapped = {sk.index(v) for v in jm.values()}
    return [i for i in range(len(sk)) if i not in mapped]


def _check_valid(out: Motion, sk: Skeleton, frames: int) -> None:
    assert out.skeleton is sk and out.num_frames == frames
    assert np.all(np.isfinite(out.local_rot)) and np.all(np.isfinite(out.root_pos))
    np.testing.assert_allclose(np.linalg.norm(out.local_rot, axis=-1), 1.0, atol=1e-9)
    # continuous: neighbouring frames on the same quaternion hemisphere
    assert np.all(np.sum(out.local_rot[1:] * out.local_rot[:-1], axis=-1) > 0)


def test_human_round_trip_keeps_limb_directions(walk, skeletons):
    sk = skeletons["spearman"]
    out = retarget_from_canonical(walk, sk)
    _check_valid(out, sk, walk.num_frames)
    assert out.fps == walk.fps and out.name == walk.name
    back = retarget_to_canonical(out)
    ident = {n: n for n in canonical_skeleton().names}
    cos = np.sum(_bone_dirs(walk, ident) * _bone_dirs(back, ident), axis=-1)  # (F, 8)
    assert cos.mean() > 0.99 and cos.min() > 0.95, cos.mean(axis=0)
    # the spearman's own limbs point along the canonical ones (C = identity for it)
    direct = np.sum(_bone_dirs(walk, ident) * _bone_dirs(out, auto_joint_map(sk)), axis=-1)
    assert direct.mean() > 0.99
    # the walk travels forward, scaled by the leg-length ratio
    jm = auto_joint_map(sk)
    k = source_leg_length(sk, jm) / source_leg_length(canonical_skeleton(), ident)
    travel = out.positions()[-1, 0] - out.positions()[0, 0]
    can_travel = walk.root_pos[-1] - walk.root_pos[0]
    np.testing.assert_allclose(travel[[0, 2]], k * can_travel[[0, 2]], atol=0.02 * k)


@pytest.mark.parametrize("key", ["wuson", "horse", "chicken"])
def test_non_humans_walk_with_alternating_legs(walk, skeletons, key):
    sk = skeletons[key]
    jm = auto_joint_map(sk)
    out = retarget_from_canonical(walk, sk, jm)
    _check_valid(out, sk, walk.num_frames)
    c = rest_facing(sk, {k: v for k, v in jm.items() if k in ("l_hip", "r_hip", "l_ankle", "r_ankle")})
    pos = out.positions()
    leg = source_leg_length(sk, jm)
    pelvis = pos[:, sk.index(jm["pelvis"])]
    fwd = {}
    for s in "lr":
        for n in ("knee", "ankle", "foot"):
            if f"{s}_{n}" in jm:
                rel = pos[:, sk.index(jm[f"{s}_{n}"])] - pelvis
                assert rel.std(axis=0).max() > 0.03 * leg, (key, s, n)
        fwd[s] = (pos[:, sk.index(jm[f"{s}_ankle"])] - pelvis) @ c[2]
    assert np.corrcoef(fwd["l"], fwd["r"])[0, 1] < -0.5
    rest_pos, _ = sk.rest_global()
    if key == "wuson":  # Wuson: the front half is a second root, so the walk stays in place
        np.testing.assert_allclose(out.root_pos, np.tile(sk.offsets[0], (out.num_frames, 1)))
    else:  # it walks forward, its lowest foot touching the ground as at rest
        assert (pos[-1, 0] - pos[0, 0]) @ c[2] > 0.5 * leg
        feet = [sk.index(jm[n]) for n in FOOT_JOINTS if n in jm]
        low = (pos[:, feet] @ c[1]).min(axis=1)
        assert np.percentile(low, 5) == pytest.approx((rest_pos[feet] @ c[1]).min(), abs=1e-9)
    # the body keeps its own posture (a quadruped's spine stays horizontal): hips -> collars
    if all(f"{s}_collar" in jm for s in "lr"):
        def trunk(p: np.ndarray) -> np.ndarray:
            d = sum(p[..., sk.index(jm[f"{s}_collar"]), :] - p[..., sk.index(jm[f"{s}_hip"]), :] for s in "lr")
            return d / np.linalg.norm(d, axis=-1, keepdims=True)
        assert np.degrees(np.arccos(np.clip(trunk(pos) @ trunk(rest_pos), -1, 1))).max() < 25.0
    # joints the map lacks (tails, ears, props) keep their rest local rotation
    un = _unmapped(sk, jm)
    assert un
    dots = np.abs(np.sum(out.local_rot[:, un] * sk.rest_rot[un], axis=-1))
    assert dots.min() > 1 - 1e-9


@pytest.mark.parametrize("key", ["spearman", "wuson", "horse", "chicken"])
def test_canonical_rest_gives_target_rest(skeletons, key):
    sk = skeletons[key]
    jm = auto_joint_map(sk)
    out = retarget_from_canonical(_rest(canonical_skeleton()), sk, jm)
    _check_valid(out, sk, 4)
    pos = out.positions()
    rest_pos, _ = sk.rest_global()
    up = rest_facing(sk, {k: v for k, v in jm.items() if k in ("l_hip", "r_hip", "l_ankle", "r_ankle")})[1]
    feet = [sk.index(jm[n]) for n in FOOT_JOINTS if n in jm]
    np.testing.assert_allclose((pos[:, feet] @ up).min(axis=1), (rest_pos[feet] @ up).min(),
                               atol=1e-9 if key != "wuson" else 0.05 * sk.height())  # Wuson: in place
    # hips, knees and ankles stay near their rest places (legs hang down in both rests)
    legs = [sk.index(jm[f"{s}_{n}"]) for s in "lr" for n in ("hip", "knee", "ankle")]
    assert np.abs(pos[:, legs] - rest_pos[legs]).max() < 0.1 * sk.height()
    assert np.abs(np.sum(out.local_rot[:, _unmapped(sk, jm)] * sk.rest_rot[_unmapped(sk, jm)], -1)).min() > 1 - 1e-9
    # a rest_motion equal to the skeleton's rest changes nothing
    again = retarget_from_canonical(_rest(canonical_skeleton()), sk, jm, rest_motion=_rest(sk, 1))
    np.testing.assert_allclose(again.positions(), pos, atol=1e-9)


def test_errors_name_the_problem(walk, skeletons):
    hawk = next(iter(load_motions(shared("characters", "zeroad", "hawk.glb")).values())).skeleton
    with pytest.raises(SkeletonError, match="cannot find both legs"):
        retarget_from_canonical(walk, hawk)
    sk = skeletons["horse"]
    with pytest.raises(SkeletonError, match="not on the canonical skeleton"):
        retarget_from_canonical(_rest(sk), sk)
    bad = {k: v for k, v in auto_joint_map(sk).items() if k != "l_knee"}
    with pytest.raises(SkeletonError, match="l_knee"):
        retarget_from_canonical(walk, sk, bad)
    with pytest.raises(SkeletonError, match="rest_motion"):
        retarget_from_canonical(walk, sk, rest_motion=_rest(skeletons["wuson"]))
