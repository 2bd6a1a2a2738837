#!/usr/bin/env node
// A second motions client: sample a character bundle with onnxruntime-node.
// Written from docs/engine-integration.md alone (section numbers below are that page's); the
// browser-safe parts (tokenizer, style bank, sampler, decoding) are ES modules in lib/, shared
// with the web page (clients/web).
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
import { badManifestPath, encodersIdBytes, lookup } from "./lib/bank.mjs";
import { decode } from "./lib/decode.mjs";
import { ClientError, parseNpy, readNpz } from "./lib/npy.mjs";
import { alphaBar, checkSampler, pairs, sample } from "./lib/sampler.mjs";
import { Tokenizer } from "./lib/tokenizer.mjs";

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
    if (badManifestPath(rel)) throw new ClientError(`${mpath}: bad path ${rel}`);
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

function encodersId(m) {
  return createHash("sha256").update(encodersIdBytes(m)).digest("hex");
}

const readBytes = (path) => new Uint8Array(readFileSync(path));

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
    const tok = new Tokenizer(JSON.parse(readFileSync(argv[1], "utf8")));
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
    const ids = new Tokenizer(JSON.parse(readFileSync(join(args.encoders, enc.text.tokenizer), "utf8"))).encode(args.style);
    const text = await ort.InferenceSession.create(join(args.encoders, enc.text.file));
    const t = (arr) => new ort.Tensor("int64", BigInt64Array.from(arr.map(BigInt)), [1, arr.length]);
    const res = await text.run({ [enc.text.inputs[0]]: t(ids), [enc.text.inputs[1]]: t(ids.map(() => 1)) });
    z = Array.from(res[enc.text.output].data);
    const bank = readNpz(readBytes(join(args.bundle, m.style_bank.file)), join(args.bundle, m.style_bank.file));
    code = lookup(bank, z, m.style_bank.k, m.style_bank.temperature);
    nearest = code.nearest;
  } else {
    code = JSON.parse(readFileSync(args.code, "utf8"));
  }
  const noise = parseNpy(readBytes(args.noise));
  const shape = noise.shape;
  const [B, F, D] = shape;
  if (shape.length !== 3 || D !== m.feature_layout.dim) throw new ClientError(`noise must be (B, F, ${m.feature_layout.dim}), got (${shape})`);
  const sd = m.sampler_defaults;
  const dpm = checkSampler(sd);
  const steps = args.steps ?? sd.steps, alpha = args.alpha ?? sd.alpha;
  const ab = alphaBar(m.schedule);
  // memory pattern off, as the Python runtime: a lower peak for long clips, no slower
  const den = await ort.InferenceSession.create(join(args.bundle, m.graphs.denoiser.file), { enableMemPattern: false });
  const C = code.f_p.length;
  const rep = (v) => new ort.Tensor("float32", Float32Array.from({ length: B * C }, (_, i) => v[i % C]), [B, C]);
  const cond = { f_p: rep(code.f_p), mu: rep(code.mu), sigma: rep(code.sigma),
                 alpha: new ort.Tensor("float32", new Float32Array(B).fill(alpha), [B]) };
  const denoise = async (xs, t) => (await den.run({ x_s: new ort.Tensor("float32", xs, [B, F, D]),
                                                   s: new ort.Tensor("float32", new Float32Array(B).fill(t), [B]),
                                                   ...cond })).x0.data;
  const x = await sample(denoise, ab, pairs(m.schedule.num_steps, steps), noise.data, dpm);  // float64 between steps (§5.3)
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
