"""Rotation conversions, batched over any leading dimensions (numpy only).

Glossary (the suffix of every array name and the letters in every function name):

- ``Q``  quaternion, shape (..., 4), **xyzw** order (glTF order), unit norm.
- ``R``  rotation matrix, shape (..., 3, 3); it rotates column vectors: ``v' = R @ v``.
- ``R6`` 6-D rotation (Zhou et al. 2019), shape (..., 6): the first two *columns* of R,
  concatenated ``[R[:, 0], R[:, 1]]``.
- ``A``  axis-angle, shape (..., 3): unit axis times the angle in radians.
- ``E``  Euler angles, shape (..., 3), in radians unless ``degrees=True``, applied in the
  order of an ``order`` string such as ``"ZXY"``: intrinsic rotations, as BVH channels are
  listed, so ``R = R_Z @ R_X @ R_Y``.

Composition is ``q_mul(a, b)``: apply ``b`` first, then ``a`` (the same as ``R_a @ R_b``).
Every function accepts arrays of any leading shape and returns float64 unless the input
was float32.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def _f(x) -> np.ndarray:
    a = np.asarray(x)
    return a if a.dtype in (np.float32, np.float64) else a.astype(np.float64)


# --------------------------------------------------------------------------- quaternions
def q_identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """Identity quaternions of the given leading shape, (..., 4) xyzw."""
    q = np.zeros(tuple(shape) + (4,))
    q[..., 3] = 1.0
    return q


def q_normalize(q) -> np.ndarray:
    """Unit quaternions; a zero quaternion becomes the identity."""
    q = _f(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)  # not einsum: its other summation order moves the last bit
    out = q / np.maximum(n, _EPS)
    small = n[..., 0] <= _EPS
    if np.any(small):
        out[small] = q_identity().astype(q.dtype)
    return out


def q_conj(q) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = _f(q)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


q_inv = q_conj


def q_mul(a, b) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b, then a), broadcast over leading dims."""
    a, b = _f(a), _f(b)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), np.result_type(a, b))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def q_rotate(q, v) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by quaternions ``q`` (..., 4)."""
    q, v = _f(q), _f(v)
    u = q[..., :3]
    w = q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def q_continuous(q, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions lie in one hemisphere
    (dot product >= 0). The rotations are unchanged; interpolation becomes short-path."""
    q = np.array(_f(q), copy=True)
    q = np.moveaxis(q, axis, 0)
    for i in range(1, q.shape[0]):
        flip = np.sum(q[i] * q[i - 1], axis=-1, keepdims=True) < 0
        q[i] = np.where(flip, -q[i], q[i])
    return np.moveaxis(q, 0, axis)


def q_slerp(a, b, t) -> np.ndarray:
    """Spherical linear interpolation from ``a`` (t=0) to ``b`` (t=1), shortest path.

    ``t`` broadcasts against the leading dims of ``a`` and ``b`` (give it shape (..., 1) or a
    scalar)."""
    a, b = q_normalize(a), q_normalize(b)
    t = np.asarray(t, dtype=a.dtype)
    if t.ndim == a.ndim - 1:
        t = t[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-6
    safe = np.where(near, 1.0, sin)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    return q_normalize(wa * a + wb * b)


def q_between(u, v) -> np.ndarray:
    """The shortest rotation taking direction ``u`` to direction ``v`` (both (..., 3))."""
    u, v = _f(u), _f(v)
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), _EPS)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)
    w = 1.0 + np.sum(u * v, axis=-1, keepdims=True)
    xyz = np.cross(u, v)
    # Opposite vectors: rotate 180 degrees about any axis orthogonal to u.
    opposite = w[..., 0] < 1e-9
    if np.any(opposite):
        alt = np.cross(u, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(alt, axis=-1) < 1e-6
        alt = np.where(small[..., None], np.cross(u, np.array([0.0, 1.0, 0.0])), alt)
        xyz = np.where(opposite[..., None], alt, xyz)
        w = np.where(opposite[..., None], 0.0, w)
    return q_normalize(np.concatenate([xyz, w], axis=-1))


# --------------------------------------------------------------------------- matrices
def q_to_r(q) -> np.ndarray:
    """Quaternions (..., 4) xyzw to rotation matrices (..., 3, 3)."""
    q = q_normalize(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    r = np.empty(q.shape[:-1] + (3, 3), q.dtype)
    r[..., 0, 0], r[..., 0, 1], r[..., 0, 2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
    r[..., 1, 0], r[..., 1, 1], r[..., 1, 2] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
    r[..., 2, 0], r[..., 2, 1], r[..., 2, 2] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
    return r


def r_to_q(r) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to unit quaternions (..., 4) xyzw with w >= 0.

    Uses the numerically stable branch on the largest diagonal term (Shepperd's method)."""
    r = _f(r)
    m00, m01, m02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    m10, m11, m12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    m20, m21, m22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack(
        [
            np.stack([m21 - m12, m02 - m20, m10 - m01, 1.0 + tr], -1),
            np.stack([1.0 + m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12], -1),
            np.stack([m01 + m10, 1.0 - m00 + m11 - m22, m12 + m21, m02 - m20], -1),
            np.stack([m02 + m20, m12 + m21, 1.0 - m00 - m11 + m22, m10 - m01], -1),
        ],
        axis=-2,
    )  # (..., 4 candidates, 4)
    pick = np.argmax(np.stack([tr, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    q = q_normalize(q)
    return np.where(q[..., 3:] < 0, -q, q)


def r_to_r6(r) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to 6-D: the first two columns, (..., 6)."""
    r = _f(r)
    return np.concatenate([r[..., :, 0], r[..., :, 1]], axis=-1)


def r6_to_r(r6) -> np.ndarray:
    """6-D rotations (..., 6) to matrices by Gram-Schmidt (Zhou et al. 2019, Eq. 15-16).
    Any 6-vector with two non-parallel halves gives a valid rotation."""
    r6 = _f(r6)
    a, b = r6[..., :3], r6[..., 3:]
    c0 = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), _EPS)
    b = b - np.sum(c0 * b, axis=-1, keepdims=True) * c0
    c1 = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), _EPS)
    c2 = np.cross(c0, c1)
    return np.stack([c0, c1, c2], axis=-1)


def q_to_r6(q) -> np.ndarray:
    """Quaternions (..., 4) to 6-D rotations (..., 6)."""
    return r_to_r6(q_to_r(q))


def r6_to_q(r6) -> np.ndarray:
    """6-D rotations (..., 6) to quaternions (..., 4), w >= 0."""
    return r_to_q(r6_to_r(r6))


# --------------------------------------------------------------------------- axis-angle
def a_to_q(a) -> np.ndarray:
    """Axis-angle (..., 3) to quaternions (..., 4)."""
    a = _f(a)
    angle = np.linalg.norm(a, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 as x -> 0
    k = np.where(angle > 1e-8, np.sin(half) / np.maximum(angle, _EPS), 0.5 - angle**2 / 48.0)
    return np.concatenate([a * k, np.cos(half)], axis=-1)


def q_to_a(q) -> np.ndarray:
    """Quaternions (..., 4) to axis-angle (..., 3) with angle in [0, pi]."""
    q = q_normalize(q)
    q = np.where(q[..., 3:] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    k = np.where(s > 1e-8, angle / np.maximum(s, _EPS), 2.0)
    return q[..., :3] * k


def axis_angle_q(axis, angle) -> np.ndarray:
    """Quaternions for rotations by ``angle`` (...,) radians about a fixed or batched axis."""
    axis = _f(axis)
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    return a_to_q(axis * np.asarray(angle, dtype=np.float64)[..., None])


# --------------------------------------------------------------------------- Euler
_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def _check_order(order: str) -> str:
    order = order.upper()
    if len(order) != 3 or any(c not in "XYZ" for c in order) or len(set(order)) != 3:
        raise ValueError(f"Euler order must be a permutation of 'XYZ', got {order!r}")
    return order


def e_to_q(e, order: str, degrees: bool = False) -> np.ndarray:
    """Euler angles (..., 3), given in the sequence of ``order`` (e.g. BVH ``"ZXY"``
    channels), to quaternions: ``q = q_order[0] * q_order[1] * q_order[2]`` (intrinsic)."""
    order = _check_order(order)
    e = _f(e)
    if degrees:
        e = np.deg2rad(e)
    q = q_identity(e.shape[:-1])
    for i, c in enumerate(order):
        q = q_mul(q, axis_angle_q(_AXES[c], e[..., i]))
    return q


def q_to_e(q, order: str, degrees: bool = False) -> np.ndarray:
    """Quaternions (..., 4) to Euler angles (..., 3) in the sequence of ``order`` such that
    ``e_to_q(q_to_e(q, order), order)`` is the same rotation. At gimbal lock the third angle
    is set to zero."""
    order = _check_order(order)
    r = q_to_r(q)
    i, j, k = ("XYZ".index(c) for c in order)
    # sign of the permutation (i, j, k)
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    # R = R_i(a) R_j(b) R_k(c): R[i, k] = sign * sin(b)
    sb = np.clip(sign * r[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.sqrt(np.maximum(1.0 - sb * sb, 0.0))
    locked = cb < 1e-6
    a = np.arctan2(-sign * r[..., j, k], r[..., k, k])
    c = np.arctan2(-sign * r[..., i, j], r[..., i, i])
    # gimbal lock: put everything into a, c = 0
    a_lock = np.arctan2(sign * r[..., k, j], r[..., j, j])
    a = np.where(locked, a_lock, a)
    c = np.where(locked, 0.0, c)
    e = np.stack([a, b, c], axis=-1)
    return np.rad2deg(e) if degrees else e


# --------------------------------------------------------------------------- transforms
def trs_to_matrix(t, q, s) -> np.ndarray:
    """Translation (..., 3), rotation (..., 4) and scale (..., 3) to 4x4 matrices
    ``T @ R @ S`` (glTF node order)."""
    t, s = _f(t), _f(s)
    r = q_to_r(q) * s[..., None, :]
    m = np.zeros(r.shape[:-2] + (4, 4))
    m[..., :3, :3] = r
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def matrix_to_trs(m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decompose affine 4x4 matrices (..., 4, 4) into translation, rotation (xyzw) and
    scale, as glTF defines node matrices (no shear). A negative determinant is given to
    the x scale."""
    m = _f(m)
    t = m[..., :3, 3].copy()
    basis = m[..., :3, :3]
    s = np.linalg.norm(basis, axis=-2)  # column norms
    det = np.linalg.det(basis)
    s[..., 0] = np.where(det < 0, -s[..., 0], s[..., 0])
    r = basis / np.where(np.abs(s) > _EPS, s, 1.0)[..., None, :]
    return t, r_to_q(r), s
