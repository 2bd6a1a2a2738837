// motions in the browser: stylize a character from a text prompt with onnxruntime-web (WASM).
// Everything runs in this page (tokenizer, text encoder, style-bank lookup, sampler, feature
// decoding, glTF writing: clients/js/lib, served as ./lib); nothing is sent anywhere.
//
// The page fetches, relative to itself: characters.json, encoders/ (manifest.json,
// tokenizer.json, text_encoder.onnx), bundles/NAME/ (manifest.json, style_bank.npz,
// denoiser.onnx), characters/... (.glb), vendor/three/ and vendor/ort/ (onnxruntime-web's
// ort.wasm.min.mjs, ort-wasm-simd-threaded.mjs / .wasm). Every file a manifest lists is checked
// against its sha256 before use.
//
// For scripts: document.body.dataset.state is "loading" | "ready" | "working" | "done" | "error";
// window.__motions holds {timings: {ready, done} (ms since navigation), result: {names, nearest,
// shape}, features: {z, f_p, x (the sampled normalised features, B·F·D)}}; URL parameters:
// character=NAME, prompt=TEXT, seed=N.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import * as ort from './vendor/ort/ort.wasm.min.mjs';
import { badManifestPath, encodersIdBytes, lookup } from './lib/bank.mjs';
import { decode } from './lib/decode.mjs';
import { addAnimation, defaultName, matchRig, parseGlb, renormaliseWeights, writeGlb } from './lib/glb.mjs';
import { ClientError, parseNpy, readNpz } from './lib/npy.mjs';
import { alphaBar, checkSampler, pairs, sample } from './lib/sampler.mjs';
import { Tokenizer } from './lib/tokenizer.mjs';
import { sha256Hex } from './sha256.mjs';

const MIN_FRAMES = 8, MAX_FRAMES = 10000;  // runtime/spec.py MIN_FRAMES, runtime/limits.py MAX_OUTPUT_FRAMES
const params = new URLSearchParams(location.search);
const $ = (id) => document.getElementById(id);
const state = { timings: {}, result: null, encoders: null, bundles: new Map(), character: null, output: null };
window.__motions = state;

ort.env.wasm.wasmPaths = new URL('./vendor/ort/', location.href).href;
ort.env.wasm.numThreads = 1;  // no cross-origin isolation needed: works from any static host

function setState(s, message) {
  document.body.dataset.state = s;
  if (message !== undefined) {
    $('status').textContent = message;
    $('status').className = s === 'error' ? 'error' : '';
  }
}

function fail(e) {
  const msg = e instanceof ClientError ? e.message : `${e && e.message ? e.message : e}`;
  console.error(`motions-web: error: ${msg}`);
  setState('error', `error: ${msg}`);
  $('go').disabled = !state.character;
}

// ------------------------------------------------------------------ files
async function fetchBytes(url) {
  let r;
  try { r = await fetch(url); } catch (e) { throw new ClientError(`${url}: cannot fetch (${e.message})`); }
  if (!r.ok) throw new ClientError(`${url}: HTTP ${r.status}`);
  return new Uint8Array(await r.arrayBuffer());
}

async function fetchJson(url) {
  const b = await fetchBytes(url);
  try { return JSON.parse(new TextDecoder().decode(b)); } catch (e) { throw new ClientError(`${url}: not valid JSON (${e.message})`); }
}

async function manifestOf(dir, kind) {
  const m = await fetchJson(`${dir}/manifest.json`);
  if (m.format_version !== 1) throw new ClientError(`${dir}/manifest.json: unsupported format_version ${m.format_version}`);
  if (m.kind !== kind) throw new ClientError(`${dir}/manifest.json: kind must be ${kind}, got ${m.kind}`);
  return m;
}

/** A file a manifest lists, fetched and checked against its sha256. */
async function verified(dir, m, rel) {
  if (badManifestPath(rel) || !(rel in m.files)) throw new ClientError(`${dir}/manifest.json: ${rel} is not a listed file`);
  const b = await fetchBytes(`${dir}/${rel}`);
  const got = await sha256Hex(b);
  if (got !== m.files[rel]) throw new ClientError(`${dir}/${rel}: sha256 mismatch (manifest ${m.files[rel].slice(0, 12)}..., file ${got.slice(0, 12)}...)`);
  return b;
}

async function loadEncoders(dir) {
  const m = await manifestOf(dir, 'motions-encoders');
  const [tok, graph] = await Promise.all([verified(dir, m, m.text.tokenizer), verified(dir, m, m.text.file)]);
  const tokenizer = new Tokenizer(JSON.parse(new TextDecoder().decode(tok)));
  const session = await ort.InferenceSession.create(graph);
  return { dir, m, tokenizer, session, id: await sha256Hex(encodersIdBytes(m)) };
}

async function loadBundle(dir) {
  if (state.bundles.has(dir) && state.bundles.get(dir).denoiser) return state.bundles.get(dir);
  const m = state.bundles.has(dir) ? state.bundles.get(dir).m : await manifestOf(dir, 'motions-character-bundle');
  if (m.prediction !== 'x0') throw new ClientError(`${dir}: prediction ${m.prediction} is not supported`);
  const dpm = checkSampler(m.sampler_defaults);
  if (m.sampler_defaults.guidance !== 1) throw new ClientError(`${dir}: guidance ${m.sampler_defaults.guidance} is not supported in the page (1 only)`);
  const [bank, den] = await Promise.all([verified(dir, m, m.style_bank.file), verified(dir, m, m.graphs.denoiser.file)]);
  // memory pattern off, as the Python runtime (docs/engine-integration.md §7)
  const denoiser = await ort.InferenceSession.create(den, { enableMemPattern: false });
  const b = { dir, m, dpm, bank: readNpz(bank, `${dir}/${m.style_bank.file}`), denoiser };
  state.bundles.set(dir, b);
  return b;
}

// ------------------------------------------------------------------ sampling
function gaussian(n, seed) {  // the page's own generator (mulberry32 + Box-Muller), not numpy's
  let s = seed >>> 0;
  const u = () => { s = (s + 0x6d2b79f5) >>> 0; let t = s; t = Math.imul(t ^ (t >>> 15), t | 1);
                    t ^= t + Math.imul(t ^ (t >>> 7), t | 61); return (((t ^ (t >>> 14)) >>> 0) + 0.5) / 4294967296; };
  const out = new Float64Array(n);
  for (let i = 0; i < n; i += 2) {
    const r = Math.sqrt(-2 * Math.log(u())), a = 2 * Math.PI * u();
    out[i] = r * Math.cos(a);
    if (i + 1 < n) out[i + 1] = r * Math.sin(a);
  }
  return out;
}

async function styleCode(enc, bundle, text) {
  if (enc.id !== bundle.m.encoders.sha256) throw new ClientError(`encoders ${enc.id.slice(0, 12)}... are not the bundle's (${bundle.m.encoders.sha256.slice(0, 12)}...)`);
  const ids = enc.tokenizer.encode(text);
  const t = (arr) => new ort.Tensor('int64', BigInt64Array.from(arr.map(BigInt)), [1, arr.length]);
  const res = await enc.session.run({ [enc.m.text.inputs[0]]: t(ids), [enc.m.text.inputs[1]]: t(ids.map(() => 1)) });
  const z = res[enc.m.text.output].data;
  return { ...lookup(bundle.bank, z, bundle.m.style_bank.k, bundle.m.style_bank.temperature), z };
}

async function noiseFor(m) {
  const D = m.feature_layout.dim;
  const file = $('noise').files[0];
  if (file) {
    const nz = parseNpy(new Uint8Array(await file.arrayBuffer()));
    if (nz.shape.length !== 3 || nz.shape[2] !== D) throw new ClientError(`${file.name}: initial noise must be (variations, frames, ${D}), got (${nz.shape})`);
    if (nz.shape[1] < MIN_FRAMES || nz.shape[1] > MAX_FRAMES) throw new ClientError(`${file.name}: ${nz.shape[1]} frames, the page samples ${MIN_FRAMES} to ${MAX_FRAMES}`);
    if (!nz.data.every(Number.isFinite)) throw new ClientError(`${file.name}: initial noise must be finite`);
    return { shape: nz.shape, data: nz.data };
  }
  const B = Math.round(Number($('variations').value)), sec = Number($('seconds').value);
  if (!(B >= 1 && B <= 4)) throw new ClientError(`variations must be 1 to 4, got ${$('variations').value}`);
  const F = Math.round(sec * m.fps);
  if (!(F >= MIN_FRAMES && F <= MAX_FRAMES)) throw new ClientError(`${$('seconds').value} s is ${F} frames at ${m.fps} fps; the page samples ${MIN_FRAMES} to ${MAX_FRAMES}`);
  const seed = Math.round(Number($('seed').value));
  if (!(seed >= 0)) throw new ClientError(`seed must be >= 0, got ${$('seed').value}`);
  return { shape: [B, F, D], data: gaussian(B * F * D, seed) };
}

async function stylize() {
  const ch = state.character;
  setState('working', 'loading the models ...');
  $('go').disabled = true; $('download').disabled = true;
  const [enc, bundle] = await Promise.all([state.encoders, loadBundle(ch.bundle)]);
  const m = bundle.m;
  const text = $('prompt').value;
  if (!text.trim()) throw new ClientError('the prompt is empty');
  const alpha = Number($('alpha').value);
  const code = await styleCode(enc, bundle, text);
  const noise = await noiseFor(m);
  const [B, F, D] = noise.shape;
  const C = code.f_p.length;
  const rep = (v) => new ort.Tensor('float32', Float32Array.from({ length: B * C }, (_, i) => v[i % C]), [B, C]);
  const cond = { f_p: rep(code.f_p), mu: rep(code.mu), sigma: rep(code.sigma),
                 alpha: new ort.Tensor('float32', new Float32Array(B).fill(alpha), [B]) };
  const denoise = async (xs, t) => (await bundle.denoiser.run({ x_s: new ort.Tensor('float32', xs, [B, F, D]),
                                                                s: new ort.Tensor('float32', new Float32Array(B).fill(t), [B]),
                                                                ...cond })).x0.data;
  const steps = pairs(m.schedule.num_steps, m.sampler_defaults.steps);
  const onStep = async (done, total) => {
    $('status').textContent = `sampling: step ${done} of ${total} (${B} x ${F} frames)`;
    await new Promise((r) => setTimeout(r, 0));  // let the page draw
  };
  const x = await sample(denoise, alphaBar(m.schedule), steps, noise.data, bundle.dpm, onStep);
  const { rot, root, trans } = decode(x, noise.shape, m, false);
  // the copy: the character's file, its float skin weights renormalised, one new animation per variation
  const glb = parseGlb(ch.bytes.slice(), ch.file);
  const rig = matchRig(glb, m.skeleton);
  renormaliseWeights(glb, rig);
  const taken = new Set((glb.json.animations || []).map((a) => a.name));
  let base = defaultName(text);
  for (let k = 2; [...Array(B).keys()].some((i) => taken.has(`${base}_${i}`)); k++) base = `${defaultName(text)}${k}`;
  const N = m.feature_layout.num_joints, K = (m.feature_layout.translated || []).length;
  const names = [];
  for (let b = 0; b < B; b++) {
    names.push(`${base}_${b}`);
    addAnimation(glb, rig, { rot: rot.subarray(b * F * N * 4, (b + 1) * F * N * 4), root: root.subarray(b * F * 3, (b + 1) * F * 3),
                             trans: trans.subarray(b * F * K * 3, (b + 1) * F * K * 3),
                             translated: m.feature_layout.translated || [], frames: F, fps: m.fps, name: names[b] });
  }
  const bytes = writeGlb(glb);
  state.output = { bytes, name: `${ch.file.replace(/\.glb$/i, '')}_${base}.glb` };
  state.result = { names, nearest: code.nearest, shape: noise.shape };
  state.features = { z: Array.from(code.z), f_p: code.f_p, x: Array.from(x) };  // for scripts comparing a port (§8)
  await showModel(bytes, ch.clip, names[0]);
  state.timings.done = performance.now();
  $('download').disabled = false; $('go').disabled = false;
  const near = code.nearest.map(([n, c]) => `${n} (${c.toFixed(2)})`).join(', ');
  setState('done', `added ${names.join(', ')}: ${B} x ${F} frames at ${m.fps} fps (${(F / m.fps).toFixed(2)} s), ` +
                   `${steps.length} ${bundle.dpm ? 'DPM-Solver++' : 'DDIM'} steps, nearest styles ${near}; feet are not planted in the page`);
}

function download() {
  if (!state.output) return;
  const a = document.createElement('a');
  a.href = URL.createObjectURL(new Blob([state.output.bytes], { type: 'model/gltf-binary' }));
  a.download = state.output.name;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 60000);
}

// ------------------------------------------------------------------ viewer (as runtime/viewer: two copies side by side)
const view = $('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setSize(view.clientWidth, view.clientHeight);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f4f1);
scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8a80, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 2.0);
sun.position.set(-2, 4, 3);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(35, view.clientWidth / view.clientHeight, 0.01, 1000);
const controls = new OrbitControls(camera, renderer.domElement);
const clock = new THREE.Clock();
const shown = { panels: [], clips: [], extra: [] };

function clearScene() {
  for (const o of shown.extra) scene.remove(o);
  shown.extra = [];
  shown.panels = [];
}

async function showModel(bytes, clipA, clipB) {
  const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(bytes.slice().buffer, '', resolve,
    (e) => reject(new ClientError(`cannot show the model: ${e && e.message ? e.message : e}`))));
  const [{ clone }] = await Promise.all([import('three/addons/utils/SkeletonUtils.js')]);
  clearScene();
  const model = gltf.scene;
  const box = new THREE.Box3().setFromObject(model);
  const size = Math.max(...box.getSize(new THREE.Vector3()).toArray()) || 1;
  const grid = new THREE.GridHelper(size * 8, 32, 0xbbbbb4, 0xd6d6d0);
  grid.position.y = box.min.y;
  shown.extra.push(grid);
  scene.add(grid);
  const roots = clipB ? [model, clone(model)] : [model];
  roots.forEach((root, i) => {
    const mixer = new THREE.AnimationMixer(root);
    const helper = new THREE.SkeletonHelper(root);
    helper.visible = $('skeleton').checked;
    root.position.x = roots.length === 2 ? (i === 0 ? -0.6 : 0.6) * size : 0;
    scene.add(root, helper);
    shown.extra.push(root, helper);
    shown.panels.push({ root, mixer, helper, action: null });
  });
  shown.clips = gltf.animations;
  const fill = (sel, names, chosen) => {
    sel.innerHTML = '';
    for (const n of names) { const o = document.createElement('option'); o.value = o.textContent = n; sel.appendChild(o); }
    if (chosen) sel.value = chosen;
  };
  const names = gltf.animations.map((c) => c.name);
  fill($('clipA'), names, names.includes(clipA) ? clipA : names[0]);
  fill($('clipB'), clipB ? names : [], clipB);
  setClips();
  camera.position.set(size * 1.2, box.getCenter(new THREE.Vector3()).y + size * 0.5, size * (roots.length === 2 ? 3.2 : 2.4));
  controls.target.set(0, box.getCenter(new THREE.Vector3()).y, 0);
  controls.update();
}

function setClips() {
  const byName = (n) => shown.clips.find((c) => c.name === n) || null;
  [$('clipA').value, $('clipB').value].forEach((n, i) => {
    const p = shown.panels[i];
    if (!p) return;
    p.mixer.stopAllAction();
    const clip = byName(n);
    p.action = clip ? p.mixer.clipAction(clip) : null;
    if (p.action) p.action.play();
  });
  $('tagA').textContent = $('clipA').value ? `source: ${$('clipA').value}` : '';
  $('tagB').textContent = $('clipB').value ? `result: ${$('clipB').value}` : '';
}

function frame() {
  const dt = Math.min(clock.getDelta(), 0.1);
  for (const p of shown.panels) p.mixer.update(dt);
  controls.update();
  renderer.render(scene, camera);
  requestAnimationFrame(frame);
}

// ------------------------------------------------------------------ characters
async function useCharacter(ch) {
  setState('loading', `loading ${ch.name} ...`);
  $('go').disabled = true; $('download').disabled = true;
  state.character = null;
  const bytes = ch.bytes || await fetchBytes(ch.glb);
  const entry = state.bundles.get(ch.bundle) || { m: await manifestOf(ch.bundle, 'motions-character-bundle') };
  state.bundles.set(ch.bundle, entry);
  const m = entry.m;
  matchRig(parseGlb(bytes.slice(), ch.file), m.skeleton);  // refuse a file the bundle does not fit before any work
  state.character = { ...ch, bytes };
  $('alpha').value = String(m.sampler_defaults.alpha);
  $('alphaText').textContent = Number($('alpha').value).toFixed(2);
  $('seconds').value = String(Math.round(10 * 2 * m.character.source_frames / m.fps) / 10);
  await showModel(bytes, ch.clip, null);
  await loadBundle(ch.bundle);
  await state.encoders;
  state.timings.ready = state.timings.ready ?? performance.now();
  $('go').disabled = false;
  setState('ready', `${ch.name}: bundle ${m.name}, ${m.feature_layout.num_joints} joints, ${m.fps} fps; type a prompt and stylize`);
}

async function useFile(file, catalog) {
  const bytes = new Uint8Array(await file.arrayBuffer());
  const glb = parseGlb(bytes.slice(), file.name);
  const problems = [];
  for (const c of catalog.characters) {
    const entry = state.bundles.get(c.bundle) || { m: await manifestOf(c.bundle, 'motions-character-bundle') };
    state.bundles.set(c.bundle, entry);
    try {
      matchRig(glb, entry.m.skeleton);
    } catch (e) {
      if (!(e instanceof ClientError)) throw e;
      problems.push(`${entry.m.name}: ${e.message.replace(`${file.name}: `, '')}`);
      continue;
    }
    const names = (glb.json.animations || []).map((a) => a.name);
    const clip = names.includes(entry.m.character.animation) ? entry.m.character.animation : names[0];
    return useCharacter({ name: file.name, file: file.name, bundle: c.bundle, clip, bytes });
  }
  throw new ClientError(`${file.name}: its skeleton matches none of the bundles (${problems.join('; ')})`);
}

async function main() {
  setState('loading', 'loading ...');
  const catalog = await fetchJson('characters.json');
  state.encoders = loadEncoders(catalog.encoders);
  state.encoders.catch(fail);
  const sel = $('character');
  catalog.characters.forEach((c, i) => { const o = document.createElement('option'); o.value = String(i); o.textContent = c.name; sel.appendChild(o); });
  const wanted = catalog.characters.findIndex((c) => c.name === params.get('character'));
  sel.value = String(Math.max(wanted, 0));
  if (params.get('prompt')) $('prompt').value = params.get('prompt');
  if (params.get('seed')) $('seed').value = params.get('seed');
  const pick = () => { const c = catalog.characters[Number(sel.value)]; return useCharacter({ ...c, file: c.glb.split('/').pop() }); };
  sel.onchange = () => pick().catch(fail);
  $('file').onchange = () => { if ($('file').files[0]) useFile($('file').files[0], catalog).catch(fail); };
  $('go').onclick = () => stylize().catch(fail);
  $('download').onclick = download;
  $('alpha').oninput = () => { $('alphaText').textContent = Number($('alpha').value).toFixed(2); };
  $('clipA').onchange = setClips;
  $('clipB').onchange = setClips;
  $('skeleton').onchange = () => { for (const p of shown.panels) p.helper.visible = $('skeleton').checked; };
  window.addEventListener('dragover', (e) => { e.preventDefault(); document.body.classList.add('dragging'); });
  window.addEventListener('dragleave', () => document.body.classList.remove('dragging'));
  window.addEventListener('drop', (e) => {
    e.preventDefault();
    document.body.classList.remove('dragging');
    const f = e.dataTransfer.files[0];
    if (f) useFile(f, catalog).catch(fail);
  });
  requestAnimationFrame(frame);
  await pick();
}

window.addEventListener('resize', () => {
  camera.aspect = view.clientWidth / view.clientHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(view.clientWidth, view.clientHeight);
});
main().catch(fail);
