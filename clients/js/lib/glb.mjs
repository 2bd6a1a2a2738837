// GLB reading and the add-an-animation writer (DESIGN §9, docs/engine-integration.md §6.4), for
// node and the browser: a copy of the input with one new animation per clip, meshes, skins,
// materials and existing animations kept byte for byte (the new data is appended to the BIN
// chunk), float skin weights that fail the Khronos validator renormalised as the Python writer
// does (runtime/formats/gltf/skin.py, renormalise_weights).
//
//   const glb = parseGlb(bytes, "file.glb");            // {json, bin: Uint8Array, where}
//   const rig = matchRig(glb, manifest.skeleton);       // joint nodes in the bundle's joint order
//   addAnimation(glb, rig, {rot, root, trans, translated, frames, fps, name});
//   renormaliseWeights(glb, rig);  const out = writeGlb(glb);   // Uint8Array

import { ClientError } from "./npy.mjs";

const GLB_MAGIC = 0x46546c67, JSON_CHUNK = 0x4e4f534a, BIN_CHUNK = 0x004e4942;
const FLOAT = 5126, WEIGHT_TOL = 2e-7;

/** The JSON and BIN chunk of a binary glTF 2.0 file; ClientError naming `where` otherwise. */
export function parseGlb(bytes, where = "glb") {
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (bytes.length < 20 || dv.getUint32(0, true) !== GLB_MAGIC) throw new ClientError(`${where}: not a binary glTF (.glb) file`);
  if (dv.getUint32(4, true) !== 2) throw new ClientError(`${where}: glTF version ${dv.getUint32(4, true)}, only 2 is read`);
  const total = Math.min(dv.getUint32(8, true), bytes.length);
  let json = null, bin = new Uint8Array(0);
  for (let off = 12; off + 8 <= total;) {
    const len = dv.getUint32(off, true), type = dv.getUint32(off + 4, true);
    if (off + 8 + len > total) throw new ClientError(`${where}: chunk at byte ${off} runs past the end of the file`);
    const body = bytes.subarray(off + 8, off + 8 + len);
    if (type === JSON_CHUNK && json === null) {
      try { json = JSON.parse(new TextDecoder("utf-8").decode(body)); } catch (e) { throw new ClientError(`${where}: JSON chunk is not valid JSON (${e.message})`); }
    } else if (type === BIN_CHUNK && bin.length === 0) bin = body.slice();
    off += 8 + len;
  }
  if (json === null || typeof json !== "object") throw new ClientError(`${where}: no JSON chunk`);
  for (const [i, b] of (json.buffers || []).entries()) {
    if (i > 0 || b.uri !== undefined) throw new ClientError(`${where}: buffer ${i} is an external or extra buffer; the page reads self-contained .glb files only`);
  }
  return { json, bin, where };
}

function nodeParents(nodes) {
  const parent = new Array(nodes.length).fill(-1);
  nodes.forEach((n, i) => { for (const c of n.children || []) parent[c] = i; });
  return parent;
}

/**
 * The skin whose joints carry the bundle skeleton's names, with the same hierarchy (a joint's
 * parent is its nearest ancestor among the joints). Returns {skin, nodes: node index per bundle
 * joint (skeleton.names order)}; ClientError listing the first differences otherwise.
 */
export function matchRig(glb, skeleton) {
  const { json, where } = glb;
  const nodes = json.nodes || [];
  const parent = nodeParents(nodes);
  const problems = [];
  for (const [k, skin] of (json.skins || []).entries()) {
    const joints = skin.joints || [];
    const byName = new Map(joints.map((n) => [nodes[n] && nodes[n].name, n]));
    const missing = skeleton.names.filter((n) => !byName.has(n));
    if (missing.length) { problems.push(`skin ${k} lacks joints ${missing.slice(0, 5).join(", ")}${missing.length > 5 ? " ..." : ""}`); continue; }
    if (joints.length !== skeleton.names.length) { problems.push(`skin ${k} has ${joints.length} joints, the bundle ${skeleton.names.length}`); continue; }
    const jset = new Set(joints);
    const wrong = [];
    skeleton.names.forEach((name, j) => {
      let a = parent[byName.get(name)];
      while (a >= 0 && !jset.has(a)) a = parent[a];
      const want = skeleton.parents[j] < 0 ? null : skeleton.names[skeleton.parents[j]];
      const got = a < 0 ? null : nodes[a].name;
      if (want !== got) wrong.push(`${name}'s parent is ${got ?? "none"}, the bundle's ${want ?? "none"}`);
    });
    if (wrong.length) { problems.push(`skin ${k}: ${wrong.slice(0, 3).join("; ")}`); continue; }
    const jointNodes = skeleton.names.map((n) => byName.get(n));
    const matrix = jointNodes.filter((n) => nodes[n].matrix !== undefined);
    if (matrix.length) throw new ClientError(`${where}: joint nodes given by a matrix (${nodes[matrix[0]].name}, ...) cannot be animated here; motions-runtime stylize writes them as TRS`);
    return { skin: k, nodes: jointNodes };
  }
  throw new ClientError(`${where}: no skin matches the bundle's skeleton (${problems.length ? problems.join("; ") : "the file has no skin"})`);
}

function appendView(glb, bytes) {
  const pad = (4 - (glb.bin.length % 4)) % 4;
  const out = new Uint8Array(glb.bin.length + pad + bytes.length);
  out.set(glb.bin, 0);
  out.set(bytes, glb.bin.length + pad);
  const json = glb.json;
  json.bufferViews = json.bufferViews || [];
  json.bufferViews.push({ buffer: 0, byteOffset: glb.bin.length + pad, byteLength: bytes.length });
  glb.bin = out;
  if (!json.buffers || !json.buffers.length) json.buffers = [{ byteLength: 0 }];
  json.buffers[0].byteLength = out.length;
  return json.bufferViews.length - 1;
}

/**
 * Append one animation `name`: a shared float time accessor k / fps (min/max set), a VEC4 rotation
 * channel per joint node (renormalised, float32; `rot` must be hemisphere-continuous in time, as
 * decode() returns it), a VEC3 translation channel on joint 0 (`root`) and on each `translated` joint,
 * all LINEAR, every accessor in one new bufferView.
 * @param clip {rot: (F·N·4), root: (F·3), trans: (F·K·3), translated: number[] (K joints), frames: F, fps, name}
 * @returns the new animation's index
 */
export function addAnimation(glb, rig, clip) {
  const { rot, root, trans, translated = [], frames: F, fps, name } = clip;
  const json = glb.json;
  const N = rig.nodes.length, K = translated.length;
  if ((json.animations || []).some((a) => a.name === name)) throw new ClientError(`${glb.where}: an animation named ${name} exists already`);
  const floats = new Float32Array(F + F * N * 4 + F * 3 * (1 + K));
  for (let f = 0; f < F; f++) floats[f] = f / fps;
  let at = F;
  const starts = [];
  for (let j = 0; j < N; j++) {
    starts.push(at);
    for (let f = 0; f < F; f++) {
      const o = (f * N + j) * 4;
      const n = Math.hypot(rot[o], rot[o + 1], rot[o + 2], rot[o + 3]);
      for (let c = 0; c < 4; c++) floats[at++] = rot[o + c] / n;
    }
  }
  const moves = [[0, (f, r) => root[f * 3 + r]], ...translated.map((jt, k) => [jt, (f, r) => trans[(f * K + k) * 3 + r]])];
  for (const [, get] of moves) {
    starts.push(at);
    for (let f = 0; f < F; f++) for (let r = 0; r < 3; r++) floats[at++] = get(f, r);
  }
  const view = appendView(glb, new Uint8Array(floats.buffer));
  json.accessors = json.accessors || [];
  const first = json.accessors.length;
  json.accessors.push({ bufferView: view, byteOffset: 0, componentType: FLOAT, count: F, type: "SCALAR",
                        min: [floats[0]], max: [floats[F - 1]] });
  const anim = { name, samplers: [], channels: [] };
  const targets = [...rig.nodes.map((node) => [node, "rotation", "VEC4"]),
                   ...moves.map(([j]) => [rig.nodes[j], "translation", "VEC3"])];
  targets.forEach(([node, path, type], i) => {
    json.accessors.push({ bufferView: view, byteOffset: 4 * starts[i], componentType: FLOAT, count: F, type });
    anim.samplers.push({ input: first, output: json.accessors.length - 1, interpolation: "LINEAR" });
    anim.channels.push({ sampler: anim.samplers.length - 1, target: { node, path } });
  });
  json.animations = json.animations || [];
  json.animations.push(anim);
  return json.animations.length - 1;
}

/**
 * Renormalise the float skin weights (WEIGHTS_n) of the meshes that use the rig's skin where the
 * Khronos validator would reject them (|sum − 1| > 2e-7 per non-zero weight, summed in float32 in
 * component order), in place in the BIN chunk: runtime/formats/gltf/skin.py's rule, same bits.
 * @returns the number of vertices changed
 */
export function renormaliseWeights(glb, rig) {
  const { json } = glb;
  const meshes = new Set((json.nodes || []).filter((n) => n.skin === rig.skin && n.mesh !== undefined).map((n) => n.mesh));
  const f32 = Math.fround;
  const done = new Set();
  let changed = 0;
  for (const m of [...meshes].sort((a, b) => a - b)) {
    for (const prim of json.meshes[m].primitives || []) {
      const att = prim.attributes || {};
      const ws = [];
      for (let s = 0; s < 8; s++) if (att[`WEIGHTS_${s}`] !== undefined) ws.push(att[`WEIGHTS_${s}`]);
      const key = ws.join(",");
      if (!ws.length || done.has(key)) continue;
      done.add(key);
      const accs = ws.map((a) => json.accessors[a]);
      if (accs.some((a) => a.componentType !== FLOAT || a.sparse || a.bufferView === undefined)) continue;
      const V = accs[0].count, C = 4 * ws.length;
      const dv = new DataView(glb.bin.buffer, glb.bin.byteOffset, glb.bin.byteLength);
      const addr = (s, v, c) => {
        const a = accs[s], bv = json.bufferViews[a.bufferView];
        return (bv.byteOffset || 0) + (a.byteOffset || 0) + v * (bv.byteStride || 16) + 4 * c;
      };
      const order = [];  // the validator's order: component-major over the sets
      for (let k = 0; k < 4; k++) for (let s = 0; s < ws.length; s++) order.push(s * 4 + k);
      const sum32 = (w) => { let acc = 0; for (const col of order) acc = f32(acc + (w[col] > 0 ? w[col] : 0)); return acc; };
      for (let v = 0; v < V; v++) {
        const w = new Float32Array(C);
        for (let c = 0; c < C; c++) w[c] = dv.getFloat32(addr(c >> 2, v, c & 3), true);
        let nz = 0, total = 0, neg = false;
        for (const x of w) { if (x !== 0) nz++; total += x; if (x < 0) neg = true; }
        if (!(Math.abs(sum32(w) - 1) > WEIGHT_TOL * Math.max(nz, 1)) || !(total > 0) || neg) continue;
        const sub = new Float32Array(C);
        for (let c = 0; c < C; c++) sub[c] = w[c] / total;
        let big = 0;
        for (let c = 1; c < C; c++) if (sub[c] > sub[big]) big = c;
        for (let it = 0; it < 4; it++) {
          const resid = 1 - sum32(sub);
          if (Math.abs(resid) <= 0.5 * WEIGHT_TOL) break;
          sub[big] = f32(sub[big] + resid);
        }
        for (let c = 0; c < C; c++) dv.setFloat32(addr(c >> 2, v, c & 3), sub[c], true);
        changed++;
      }
    }
  }
  return changed;
}

/** The GLB bytes of {json, bin}: JSON chunk padded with spaces, BIN chunk with zeros. */
export function writeGlb(glb) {
  const text = new TextEncoder().encode(JSON.stringify(glb.json));
  const jpad = (4 - (text.length % 4)) % 4, bpad = (4 - (glb.bin.length % 4)) % 4;
  const hasBin = glb.bin.length > 0;
  const total = 12 + 8 + text.length + jpad + (hasBin ? 8 + glb.bin.length + bpad : 0);
  const out = new Uint8Array(total);
  const dv = new DataView(out.buffer);
  dv.setUint32(0, GLB_MAGIC, true); dv.setUint32(4, 2, true); dv.setUint32(8, total, true);
  dv.setUint32(12, text.length + jpad, true); dv.setUint32(16, JSON_CHUNK, true);
  out.set(text, 20);
  out.fill(0x20, 20 + text.length, 20 + text.length + jpad);
  if (hasBin) {
    const o = 20 + text.length + jpad;
    dv.setUint32(o, glb.bin.length + bpad, true); dv.setUint32(o + 4, BIN_CHUNK, true);
    out.set(glb.bin, o + 8);
  }
  return out;
}

/** The default animation name of a text prompt: stylized_<slug> (runtime/stylize.py default_name). */
export function defaultName(text) {
  const slug = text.toLowerCase().replace(/[^a-z0-9]+/g, "_").replace(/^_+|_+$/g, "").slice(0, 40).replace(/^_+|_+$/g, "");
  return slug ? `stylized_${slug}` : "stylized";
}
