// Network features → bone rotations and root motion (docs/engine-integration.md §6),
// for node and the browser.
//
//   decode(x, [B, F, D], manifest, inPlace) -> {rot: Float64Array (B·F·N·4) local quaternions xyzw,
//     hemisphere-continuous in time; root: Float64Array (B·F·3) joint 0's local translation (file units);
//     trans: Float64Array (B·F·K·3) local translations of feature_layout.translated}
import { ClientError } from "./npy.mjs";

/** A 6-D rotation (first two matrix columns) → unit quaternion xyzw, w >= 0 (§6.2). */
export function r6ToQuat(r) {
  let a = r.slice(0, 3), b = r.slice(3, 6);
  const na = Math.hypot(...a);
  const c0 = a.map((x) => x / na);
  const d = c0[0] * b[0] + c0[1] * b[1] + c0[2] * b[2];
  const u = b.map((x, i) => x - d * c0[i]);
  const nu = Math.hypot(...u);
  const c1 = u.map((x) => x / nu);
  const c2 = [c0[1] * c1[2] - c0[2] * c1[1], c0[2] * c1[0] - c0[0] * c1[2], c0[0] * c1[1] - c0[1] * c1[0]];
  const R = (i, j) => [c0, c1, c2][j][i];  // columns
  const tr = R(0, 0) + R(1, 1) + R(2, 2);
  const cands = [tr, R(0, 0), R(1, 1), R(2, 2)];
  const k = cands.indexOf(Math.max(...cands));
  let q;
  if (k === 0) q = [R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1), 1 + tr];
  else if (k === 1) q = [1 + R(0, 0) - R(1, 1) - R(2, 2), R(0, 1) + R(1, 0), R(0, 2) + R(2, 0), R(2, 1) - R(1, 2)];
  else if (k === 2) q = [R(0, 1) + R(1, 0), 1 - R(0, 0) + R(1, 1) - R(2, 2), R(1, 2) + R(2, 1), R(0, 2) - R(2, 0)];
  else q = [R(0, 2) + R(2, 0), R(1, 2) + R(2, 1), 1 - R(0, 0) - R(1, 1) + R(2, 2), R(1, 0) - R(0, 1)];
  const n = Math.hypot(...q);
  q = q.map((x) => x / n);
  return q[3] < 0 ? q.map((x) => -x) : q;
}

function inv3(m) {
  const [a, b, c] = m[0], [d, e, f] = m[1], [g, h, i] = m[2];
  const A = e * i - f * h, B = -(d * i - f * g), C = d * h - e * g;
  const det = a * A + b * B + c * C;
  return [[A / det, -(b * i - c * h) / det, (b * f - c * e) / det],
          [B / det, (a * i - c * g) / det, -(a * f - c * d) / det],
          [C / det, -(a * h - b * g) / det, (a * e - b * d) / det]];
}

/** Denormalise and decode features x (B·F·D, normalised) of a bundle `m` (§6.1-6.3). */
export function decode(x, shape, m, inPlace) {
  const [B, F, D] = shape;
  const N = m.feature_layout.num_joints;
  const L = m.length_unit;
  const base = m.skeleton.base;
  const o = m.skeleton.offsets[0];
  // joint 0's world rest position: the base transform applied to its rest translation
  const start = [0, 1, 2].map((r) => base[r][0] * o[0] + base[r][1] * o[1] + base[r][2] * o[2] + base[r][3]);
  const binv = inv3(base.slice(0, 3).map((row) => row.slice(0, 3)));
  const tj = m.feature_layout.translated || [];  // joints with learned translations (§6.3)
  const K = tj.length;
  if (D !== 6 * N + 3 + 3 * K) throw new ClientError(`feature dim ${D} != 6N + 3 + 3K = ${6 * N + 3 + 3 * K}`);
  const rot = new Float64Array(B * F * N * 4), root = new Float64Array(B * F * 3), trans = new Float64Array(B * F * K * 3);
  for (let b = 0; b < B; b++) {
    let X = start[0], Z = start[2];
    for (let f = 0; f < F; f++) {
      const row = (b * F + f) * D;
      const feat = (c) => x[row + c] * m.norm.std[c] + m.norm.mean[c];  // §6.1
      for (let j = 0; j < N; j++) {
        let q = r6ToQuat([0, 1, 2, 3, 4, 5].map((c) => feat(6 * j + c)));
        const at = ((b * F + f) * N + j) * 4;
        if (f > 0) {
          const prev = at - N * 4;
          const dot = q[0] * rot[prev] + q[1] * rot[prev + 1] + q[2] * rot[prev + 2] + q[3] * rot[prev + 3];
          if (dot < 0) q = q.map((v) => -v);
        }
        rot.set(q, at);
      }
      if (f > 0 && !inPlace) { X += feat(6 * N) * L; Z += feat(6 * N + 1) * L; }
      const pw = [X - base[0][3], feat(6 * N + 2) * L - base[1][3], Z - base[2][3]];
      const at = (b * F + f) * 3;
      for (let r = 0; r < 3; r++) root[at + r] = binv[r][0] * pw[0] + binv[r][1] * pw[1] + binv[r][2] * pw[2];
      tj.forEach((j, k) => {
        const isRoot = m.skeleton.parents[j] < 0;
        for (let r = 0; r < 3; r++) trans[((b * F + f) * K + k) * 3 + r] = feat(6 * N + 3 + 3 * k + r) * L + (isRoot ? root[at + r] : 0);
      });
    }
  }
  return { rot, root, trans };
}
