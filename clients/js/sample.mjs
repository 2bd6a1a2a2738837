#!/usr/bin/env node
// A second motions client: sample a character bundle with onnxruntime-node.
// Written from docs/engine-integration.md alone (section numbers below are that page's).
//
//   node clients/js/sample.mjs --bundle DIR --encoders DIR (--style TEXT | --code CODE.json)
//        --noise X_T.npy [--steps K] [--alpha A] [--in-place] --out RESULT.json
//   node clients/js/sample.mjs --tokenize TOKENIZER.json TEXT...      (one JSON id list per text)
//
// X_T.npy: the initial noise x_T, float64 or float32 (B, F, D) (§5.3: an engine's generator
// differs from numpy's, so a port is compared on the same x_T). DDIM with eta = 0 or
// DPM-Solver++(2M) (the bundle's sampler_defaults): neither needs other random numbers.
// RESULT.json: {"z", "nearest", "f_p", "mu", "sigma", "shape": [B, F, D], "x" (normalised
// features, B·F·D), "rotations" (B·F·N·4 local quaternions xyzw), "root" (B·F·3 joint 0's
// local translation), "translations" (B·F·K·3 local translations of feature_layout.translated)}.

import { createHash } from "node:crypto";
import { existsSync, readdirSync, readFileSync, writeFileSync } from "node:fs";
import { join, relative } from "node:path";
import ort from "onnxruntime-node";

class ClientError extends Error {}

// ------------------------------------------------------------------ files (§1)
function sha256(path) {
  return createHash("sha256").update(readFileSync(path)).digest("hex");
}

function listOnnx(dir, root = dir, out = []) {
  for (const e of readdirSync(dir, { withFileTypes: true })) {
    const p = join(dir, e.name);
    if (e.isDirectory()) listOnnx(p, root, out);
    else if (e.name.endsWith(".onnx")) out.push(relative(root, p).split("\\").join("/"));
  }
  return out;
}

function verifyDir(dir, kind) {
  const mpath = join(dir, "manifest.json");
  if (!existsSync(mpath)) throw new ClientError(`${mpath}: missing`);
  const m = JSON.parse(readFileSync(mpath, "utf8"));
  if (m.format_version !== 1) throw new ClientError(`${mpath}: unsupported format_version ${m.format_version}`);
  if (m.kind !== kind) throw new ClientError(`${mpath}: kind must be ${kind}, got ${m.kind}`);
  for (const [rel, digest] of Object.entries(m.files)) {
    if (rel.startsWith("/") || rel.split("/").includes("..")) throw new ClientError(`${mpath}: bad path ${rel}`);
    const p = join(dir, rel);
    if (!existsSync(p)) throw new ClientError(`${p}: missing (listed in manifest.json)`);
    const got = sha256(p);
    if (got !== digest) throw new ClientError(`${p}: sha256 mismatch (manifest ${digest.slice(0, 12)}..., file ${got.slice(0, 12)}...)`);
  }
  for (const rel of listOnnx(dir)) {
    if (!(rel in m.files)) throw new ClientError(`${join(dir, rel)}: not listed in manifest.json`);
  }
  return m;
}

// canonical JSON: keys sorted, separators "," and ":", non-ASCII as \uXXXX (§1)
function canonicalJson(v) {
  if (v === null || typeof v !== "object") {
    const s = JSON.stringify(v);
    return typeof v === "string" ? s.replace(/[\u007f-\uffff]/g, (c) => "\\u" + c.charCodeAt(0).toString(16).padStart(4, "0")) : s;
  }
  if (Array.isArray(v)) return "[" + v.map(canonicalJson).join(",") + "]";
  const keys = Object.keys(v).sort();
  return "{" + keys.map((k) => canonicalJson(k) + ":" + canonicalJson(v[k])).join(",") + "}";
}

function encodersId(m) {
  const core = {};
  for (const [k, v] of Object.entries(m)) if (k !== "parity" && k !== "created_by") core[k] = v;
  return createHash("sha256").update(Buffer.from(canonicalJson(core), "utf8")).digest("hex");
}

// ------------------------------------------------------------------ .npy / .npz
function parseNpy(buf) {
  if (buf.readUInt32BE(0) !== 0x934e554d) throw new ClientError("not a .npy file");
  const major = buf[6];
  const hlen = major === 1 ? buf.readUInt16LE(8) : buf.readUInt32LE(8);
  const start = major === 1 ? 10 : 12;
  const header = buf.subarray(start, start + hlen).toString("latin1");
  const descr = /'descr':\s*'([^']+)'/.exec(header)[1];
  if (/'fortran_order':\s*True/.test(header)) throw new ClientError("fortran-order .npy is not supported");
  const shapeStr = /'shape':\s*\(([^)]*)\)/.exec(header)[1];
  const shape = shapeStr.split(",").map((s) => s.trim()).filter((s) => s).map(Number);
  const n = shape.reduce((a, b) => a * b, 1);
  const body = buf.subarray(start + hlen);
  const copy = (bytes) => { const b = Buffer.alloc(bytes); body.copy(b, 0, 0, bytes); return b.buffer; };
  if (descr === "<f4") return { shape, data: new Float32Array(copy(4 * n)) };
  if (descr === "<f8") return { shape, data: new Float64Array(copy(8 * n)) };
  const u = /^<U(\d+)$/.exec(descr);
  if (u) {  // fixed-width UTF-32LE strings
    const w = Number(u[1]);
    const out = [];
    for (let i = 0; i < n; i++) {
      let s = "";
      for (let j = 0; j < w; j++) {
        const cp = body.readUInt32LE((i * w + j) * 4);
        if (cp === 0) break;
        s += String.fromCodePoint(cp);
      }
      out.push(s);
    }
    return { shape, data: out };
  }
  throw new ClientError(`unsupported .npy dtype ${descr}`);
}

function readNpz(path) {  // numpy's savez: a zip of stored (uncompressed) .npy members, zip64 headers
  const buf = readFileSync(path);
  const out = {};
  let off = 0;
  while (off + 30 <= buf.length && buf.readUInt32LE(off) === 0x04034b50) {
    const method = buf.readUInt16LE(off + 8);
    let csize = buf.readUInt32LE(off + 18);
    const nlen = buf.readUInt16LE(off + 26);
    const xlen = buf.readUInt16LE(off + 28);
    const name = buf.subarray(off + 30, off + 30 + nlen).toString("utf8");
    const extra = buf.subarray(off + 30 + nlen, off + 30 + nlen + xlen);
    if (csize === 0xffffffff) {  // zip64 extended information: uncompressed, compressed sizes (8 bytes each)
      for (let e = 0; e + 4 <= extra.length;) {
        const id = extra.readUInt16LE(e), size = extra.readUInt16LE(e + 2);
        if (id === 0x0001) csize = Number(extra.readBigUInt64LE(e + 4 + 8));
        e += 4 + size;
      }
    }
    if (method !== 0) throw new ClientError(`${path}: member ${name} is compressed (method ${method})`);
    const dataStart = off + 30 + nlen + xlen;
    out[name.replace(/\.npy$/, "")] = parseNpy(buf.subarray(dataStart, dataStart + csize));
    off = dataStart + csize;
  }
  return out;
}

// ------------------------------------------------------------------ tokenizer (§4.1)
const ASCII_PUNCT = new Set("!\"#$%&'()*+,-./:;<=>?@[\\]^_`{|}~");
function isPunct(c) { return ASCII_PUNCT.has(c) || /\p{P}/u.test(c); }
function isCjk(cp) {
  return (cp >= 0x4e00 && cp <= 0x9fff) || (cp >= 0x3400 && cp <= 0x4dbf) || (cp >= 0x20000 && cp <= 0x2a6df) ||
    (cp >= 0x2a700 && cp <= 0x2b73f) || (cp >= 0x2b740 && cp <= 0x2b81f) || (cp >= 0x2b820 && cp <= 0x2ceaf) ||
    (cp >= 0xf900 && cp <= 0xfaff) || (cp >= 0x2f800 && cp <= 0x2fa1f);
}

class Tokenizer {
  constructor(path) {
    const t = JSON.parse(readFileSync(path, "utf8"));
    this.vocab = new Map(Object.entries(t.model.vocab));
    this.unk = t.model.unk_token;
    this.prefix = t.model.continuing_subword_prefix;
    this.maxChars = t.model.max_input_chars_per_word;
    this.maxLen = t.truncation ? t.truncation.max_length : 512;
    // added (special) tokens are matched in the raw text first, before normalisation
    this.added = (t.added_tokens || []).filter((a) => !a.normalized).sort((a, b) => b.content.length - a.content.length);
  }

  normalize(text) {
    let s = "";
    for (const c of text) {
      const cp = c.codePointAt(0);
      if (cp === 0 || cp === 0xfffd) continue;
      if (/\s/u.test(c)) { s += " "; continue; }
      if (/\p{Cc}|\p{Cf}/u.test(c)) continue;
      s += isCjk(cp) ? ` ${c} ` : c;
    }
    return s.toLowerCase().normalize("NFD").replace(/\p{Mn}/gu, "");
  }

  words(text) {
    const out = [];
    for (const chunk of this.normalize(text).split(" ")) {
      let cur = "";
      for (const c of chunk) {
        if (isPunct(c)) { if (cur) out.push(cur); out.push(c); cur = ""; } else cur += c;
      }
      if (cur) out.push(cur);
    }
    return out;
  }

  wordpiece(word) {
    const chars = Array.from(word);
    if (chars.length > this.maxChars) return [this.vocab.get(this.unk)];
    const ids = [];
    for (let start = 0; start < chars.length;) {
      let end = chars.length, found = null;
      while (start < end) {
        const piece = (start > 0 ? this.prefix : "") + chars.slice(start, end).join("");
        if (this.vocab.has(piece)) { found = this.vocab.get(piece); break; }
        end--;
      }
      if (found === null) return [this.vocab.get(this.unk)];
      ids.push(found);
      start = end;
    }
    return ids;
  }

  pieces(text) {  // [{id}] for an added token, [{text}] for the stretches between them
    const out = [];
    let cur = "";
    for (let i = 0; i < text.length;) {
      const hit = this.added.find((a) => text.startsWith(a.content, i));
      if (hit) { if (cur) out.push({ text: cur }); out.push({ id: hit.id }); cur = ""; i += hit.content.length; }
      else { cur += text[i]; i++; }
    }
    if (cur) out.push({ text: cur });
    return out;
  }

  encode(text) {
    const ids = this.pieces(text).flatMap((p) => (p.id !== undefined ? [p.id] : this.words(p.text).flatMap((w) => this.wordpiece(w))))
      .slice(0, this.maxLen - 2);
    return [this.vocab.get("[CLS]"), ...ids, this.vocab.get("[SEP]")];
  }
}

// ------------------------------------------------------------------ style bank (§4.4)
function unit(v) {
  const n = Math.max(Math.hypot(...v), 1e-8);
  return v.map((x) => x / n);
}

function lookup(bank, z, k, temperature) {
  const [S, dz] = bank.proj.shape;
  const C = bank.f_p.shape[1];
  const w = bank.text_weight ? bank.text_weight.data[0] : 0;
  z = unit(Array.from(z));
  const cos = new Float64Array(S);
  for (let i = 0; i < S; i++) {
    let a = 0, b = 0;
    for (let j = 0; j < dz; j++) { a += bank.proj.data[i * dz + j] * z[j]; b += (bank.label ? bank.label.data[i * dz + j] : 0) * z[j]; }
    cos[i] = (1 - w) * a + w * b;
  }
  // proj and label rows are unit length in a bank written by motions-export
  const order = Array.from(cos.keys()).sort((a, b) => cos[b] - cos[a] || a - b);
  const top = order.slice(0, Math.max(1, Math.min(k, S)));
  const mx = cos[top[0]];
  const ws = top.map((i) => Math.exp((cos[i] - mx) / temperature));
  const sum = ws.reduce((a, b) => a + b, 0);
  const mix = (arr) => {
    const out = new Float64Array(C);
    top.forEach((i, r) => { for (let c = 0; c < C; c++) out[c] += (ws[r] / sum) * arr.data[i * C + c]; });
    return Array.from(out);
  };
  return { f_p: mix(bank.f_p), mu: mix(bank.mu), sigma: mix(bank.sigma),
           nearest: order.slice(0, 3).map((i) => [bank.styles.data[i], cos[i]]) };
}

// ------------------------------------------------------------------ schedule (§5.1, §5.2)
function alphaBar(schedule) {
  const T = schedule.num_steps;
  const betas = new Float64Array(T);
  if (schedule.kind === "cosine") {
    const f = (i) => Math.cos(((i / T + schedule.s) / (1 + schedule.s)) * Math.PI / 2) ** 2;
    for (let t = 0; t < T; t++) betas[t] = Math.max(Math.min(1 - f(t + 1) / f(t), schedule.max_beta), 1e-12);
  } else if (schedule.kind === "linear") {
    const k = 1000 / T, a = k * schedule.beta_start, b = k * schedule.beta_end;
    for (let t = 0; t < T; t++) betas[t] = T === 1 ? a : a + (b - a) * t / (T - 1);
  } else throw new ClientError(`schedule kind ${schedule.kind} is not supported`);
  const ab = new Float64Array(T);
  let p = 1;
  for (let t = 0; t < T; t++) { p *= 1 - betas[t]; ab[t] = p; }
  return ab;
}

function roundHalfEven(x) {
  const r = Math.round(x);
  return Math.abs(x % 1) === 0.5 && r % 2 !== 0 ? r - 1 : r;
}

function pairs(T, K) {
  const ts = [];
  for (let i = 0; i < K; i++) ts.push(roundHalfEven(K === 1 ? T - 1 : (T - 1) - (T - 1) * i / (K - 1)));
  const out = [];
  for (let i = 0; i < K; i++) out.push([ts[i], i + 1 < K ? ts[i + 1] : -1]);
  return out;
}

// ------------------------------------------------------------------ features → pose (§6)
function r6ToQuat(r) {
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

function decode(x, shape, m, inPlace) {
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

// ------------------------------------------------------------------ main
function parseArgs(argv) {
  const a = { steps: null, alpha: null, inPlace: false };
  for (let i = 0; i < argv.length; i++) {
    const k = argv[i], v = () => { if (i + 1 >= argv.length) throw new ClientError(`${k} needs a value`); return argv[++i]; };
    if (k === "--bundle") a.bundle = v();
    else if (k === "--encoders") a.encoders = v();
    else if (k === "--style") a.style = v();
    else if (k === "--code") a.code = v();
    else if (k === "--noise") a.noise = v();
    else if (k === "--steps") a.steps = Number(v());
    else if (k === "--alpha") a.alpha = Number(v());
    else if (k === "--in-place") a.inPlace = true;
    else if (k === "--out") a.out = v();
    else throw new ClientError(`unknown argument ${k}`);
  }
  for (const k of ["bundle", "noise", "out"]) if (!a[k]) throw new ClientError(`--${k} is required`);
  if (!a.style === !a.code) throw new ClientError("give exactly one of --style TEXT and --code CODE.json");
  if (a.style && !a.encoders) throw new ClientError("--style needs --encoders DIR");
  return a;
}

async function main(argv) {
  if (argv[0] === "--tokenize") {  // --tokenize TOKENIZER.json TEXT...: print each text's ids as JSON lines
    const tok = new Tokenizer(argv[1]);
    for (const t of argv.slice(2)) console.log(JSON.stringify(tok.encode(t)));
    return 0;
  }
  const args = parseArgs(argv);
  const m = verifyDir(args.bundle, "motions-character-bundle");
  if (m.prediction !== "x0") throw new ClientError(`prediction ${m.prediction} is not supported`);
  let code, z = null, nearest = [];
  if (args.style) {
    const enc = verifyDir(args.encoders, "motions-encoders");
    const id = encodersId(enc);
    if (id !== m.encoders.sha256) throw new ClientError(`encoders ${id.slice(0, 12)}... are not the bundle's (${m.encoders.sha256.slice(0, 12)}...)`);
    const ids = new Tokenizer(join(args.encoders, enc.text.tokenizer)).encode(args.style);
    const text = await ort.InferenceSession.create(join(args.encoders, enc.text.file));
    const t = (arr) => new ort.Tensor("int64", BigInt64Array.from(arr.map(BigInt)), [1, arr.length]);
    const res = await text.run({ [enc.text.inputs[0]]: t(ids), [enc.text.inputs[1]]: t(ids.map(() => 1)) });
    z = Array.from(res[enc.text.output].data);
    const bank = readNpz(join(args.bundle, m.style_bank.file));
    code = lookup(bank, z, m.style_bank.k, m.style_bank.temperature);
    nearest = code.nearest;
  } else {
    code = JSON.parse(readFileSync(args.code, "utf8"));
  }
  const noise = parseNpy(readFileSync(args.noise));
  const shape = noise.shape;
  const [B, F, D] = shape;
  if (shape.length !== 3 || D !== m.feature_layout.dim) throw new ClientError(`noise must be (B, F, ${m.feature_layout.dim}), got (${shape})`);
  const sd = m.sampler_defaults;
  const dpm = sd.sampler === "dpmpp_2m";  // DPM-Solver++(2M), engine doc §5.3
  if (!(dpm || (sd.sampler === "ddim" && sd.eta === 0))) {
    throw new ClientError("this client runs DDIM with eta = 0 or DPM-Solver++(2M) only");
  }
  const steps = args.steps ?? sd.steps, alpha = args.alpha ?? sd.alpha;
  const ab = alphaBar(m.schedule);
  // memory pattern off, as the Python runtime: a lower peak for long clips, no slower
  const den = await ort.InferenceSession.create(join(args.bundle, m.graphs.denoiser.file), { enableMemPattern: false });
  const C = code.f_p.length;
  const rep = (v) => new ort.Tensor("float32", Float32Array.from({ length: B * C }, (_, i) => v[i % C]), [B, C]);
  const cond = { f_p: rep(code.f_p), mu: rep(code.mu), sigma: rep(code.sigma),
                 alpha: new ort.Tensor("float32", new Float32Array(B).fill(alpha), [B]) };
  let x = Float64Array.from(noise.data);  // x_T; kept in float64 between steps (§5.3)
  const lam = (a) => 0.5 * (Math.log(a) - Math.log1p(-a));  // half log-SNR
  let prev = null;  // DPM-Solver++: [x0, h] of the last step
  for (const [t, tp] of pairs(m.schedule.num_steps, steps)) {
    const out = await den.run({ x_s: new ort.Tensor("float32", Float32Array.from(x), [B, F, D]),
                                s: new ort.Tensor("float32", new Float32Array(B).fill(t), [B]), ...cond });
    const x0 = out.x0.data;
    if (tp === -1) { x = Float64Array.from(x0); break; }
    const at = ab[t], ap = ab[tp];
    if (dpm) {
      const h = lam(ap) - lam(at), cx = Math.sqrt((1 - ap) / (1 - at)), c0 = Math.sqrt(ap) * Math.expm1(-h);
      const r = prev ? prev[1] / h : 0;
      const x0c = Float64Array.from(x0);
      for (let i = 0; i < x.length; i++) {
        const d = prev ? (1 + 1 / (2 * r)) * x0c[i] - (1 / (2 * r)) * prev[0][i] : x0c[i];
        x[i] = cx * x[i] - c0 * d;
      }
      prev = [x0c, h];
      continue;
    }
    for (let i = 0; i < x.length; i++) {
      const eps = (x[i] - Math.sqrt(at) * x0[i]) / Math.sqrt(1 - at);
      x[i] = Math.sqrt(ap) * x0[i] + Math.sqrt(Math.max(1 - ap, 0)) * eps;
    }
  }
  const { rot, root, trans } = decode(x, shape, m, args.inPlace);
  writeFileSync(args.out, JSON.stringify({ z, nearest, f_p: code.f_p, mu: code.mu, sigma: code.sigma, shape,
                                           x: Array.from(x), rotations: Array.from(rot), root: Array.from(root),
                                           translations: Array.from(trans) }));
  console.log(`wrote ${args.out}: ${B} x ${F} frames, ${steps} ${dpm ? "DPM-Solver++" : "DDIM"} steps${nearest.length ? `, nearest styles ${nearest.map(([n, c]) => `${n} (${c.toFixed(2)})`).join(", ")}` : ""}`);
  return 0;
}

main(process.argv.slice(2)).then((rc) => process.exit(rc), (e) => {
  console.error(`motions-js-sample: error: ${e instanceof ClientError ? e.message : e.stack || e}`);
  process.exit(2);
});
