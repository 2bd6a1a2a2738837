// motions viewer: plays every animation of one glTF file on its mesh (three.js, no network).
// URL parameters (for scripted screenshots): a=CLIP, b=CLIP (beside it), t=SECONDS, paused=1,
// skeleton=1, speed=X. The page reports errors and readiness to its server (POST /log).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { clone as cloneSkinned } from 'three/addons/utils/SkeletonUtils.js';

const params = new URLSearchParams(location.search);
const report = (kind, message) => {
  try {
    navigator.sendBeacon ? navigator.sendBeacon('log', JSON.stringify({ kind, message: String(message) }))
      : fetch('log', { method: 'POST', body: JSON.stringify({ kind, message: String(message) }) });
  } catch (e) { /* the page still works without its server */ }
};
window.addEventListener('error', (e) => report('error', e.message));
window.addEventListener('unhandledrejection', (e) => report('error', e.reason));
const consoleError = console.error.bind(console);
console.error = (...a) => { report('error', a.join(' ')); consoleError(...a); };

const $ = (id) => document.getElementById(id);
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

const state = { playing: params.get('paused') !== '1', speed: parseFloat(params.get('speed') || '1'),
                time: parseFloat(params.get('t') || '0'), clips: [], panels: [], size: 1 };
window.__viewer = state;

function makePanel(root) {
  const mixer = new THREE.AnimationMixer(root);
  const helper = new THREE.SkeletonHelper(root);
  helper.visible = false;
  scene.add(root, helper);
  return { root, mixer, helper, action: null, clip: null, bone: null };
}

function setClip(panel, clip) {
  panel.mixer.stopAllAction();
  panel.clip = clip;
  panel.action = clip ? panel.mixer.clipAction(clip) : null;
  if (panel.action) panel.action.play();
  panel.root.visible = !!clip;
  panel.helper.visible = !!clip && $('skeleton').checked;
}

function duration() {
  const a = state.panels[0].clip;
  return a ? Math.max(a.duration, 1e-6) : 1;
}

function apply() {
  for (const p of state.panels) {
    if (!p.clip) continue;
    p.mixer.setTime(state.time % Math.max(p.clip.duration, 1e-6));
  }
  const d = duration();
  $('scrub').value = Math.round(1000 * ((state.time % d) / d));
  $('time').textContent = `${(state.time % d).toFixed(2)} / ${d.toFixed(2)} s`;
}

function layout() {
  const two = !!state.panels[1].clip;
  state.panels[0].root.position.x = two ? -0.6 * state.size : 0;
  state.panels[1].root.position.x = two ? 0.6 * state.size : 0;
  $('tagA').textContent = state.panels[0].clip ? state.panels[0].clip.name : '';
  $('tagB').textContent = two ? state.panels[1].clip.name : '';
}

function follow() {
  if (!$('follow').checked) return;
  const p = state.panels[0];
  if (!p.bone) return;
  const w = new THREE.Vector3();
  p.bone.getWorldPosition(w);
  const two = !!state.panels[1].clip;
  const target = new THREE.Vector3(two ? 0 : w.x, state.centerY, w.z);
  const delta = target.clone().sub(controls.target);
  controls.target.add(delta);
  camera.position.add(delta);
}

const clock = new THREE.Clock();
function frame() {
  const dt = clock.getDelta();
  if (state.playing) state.time += dt * state.speed;
  apply();
  follow();
  controls.update();
  renderer.render(scene, camera);
  requestAnimationFrame(frame);
}

function fill(select, names, chosen) {
  for (const n of names) {
    const o = document.createElement('option');
    o.value = o.textContent = n;
    select.appendChild(o);
  }
  if (chosen !== null) select.value = chosen;
}

new GLTFLoader().load('model.glb', (gltf) => {
  const model = gltf.scene;
  const box = new THREE.Box3().setFromObject(model);
  const size = box.getSize(new THREE.Vector3());
  state.size = Math.max(size.x, size.y, size.z) || 1;
  state.centerY = box.getCenter(new THREE.Vector3()).y;
  const grid = new THREE.GridHelper(state.size * 8, 32, 0xbbbbb4, 0xd6d6d0);
  grid.position.y = box.min.y;
  scene.add(grid);
  state.panels = [makePanel(model), makePanel(cloneSkinned(model))];
  for (const p of state.panels) {
    p.root.traverse((o) => { if (o.isBone && !p.bone) p.bone = o; });
  }
  state.clips = gltf.animations;
  const names = gltf.animations.map((c) => c.name);
  const a = params.get('a') ?? names[0] ?? null;
  const b = params.get('b') ?? '';
  if (a !== null && !names.includes(a)) report('error', `no clip named ${a}`);
  if (b && !names.includes(b)) report('error', `no clip named ${b}`);
  fill($('clipA'), names, a);
  fill($('clipB'), names, b);
  $('skeleton').checked = params.get('skeleton') === '1';
  $('speed').value = String(state.speed);
  const byName = (n) => gltf.animations.find((c) => c.name === n) || null;
  setClip(state.panels[0], byName(a));
  setClip(state.panels[1], b ? byName(b) : null);
  layout();
  camera.position.set(state.size * 1.2, state.centerY + state.size * 0.5, state.size * 2.4);
  controls.target.set(0, state.centerY, 0);
  $('file').textContent = params.get('name') || 'motions';
  $('play').textContent = state.playing ? 'pause' : 'play';
  $('clipA').onchange = () => { setClip(state.panels[0], byName($('clipA').value)); layout(); };
  $('clipB').onchange = () => { setClip(state.panels[1], byName($('clipB').value)); layout(); };
  $('play').onclick = () => { state.playing = !state.playing; $('play').textContent = state.playing ? 'pause' : 'play'; };
  $('scrub').oninput = () => { state.playing = false; $('play').textContent = 'play';
                               state.time = duration() * $('scrub').value / 1000; };
  $('speed').onchange = () => { state.speed = parseFloat($('speed').value); };
  $('skeleton').onchange = () => { for (const p of state.panels) p.helper.visible = !!p.clip && $('skeleton').checked; };
  apply();
  renderer.render(scene, camera);
  requestAnimationFrame(frame);
  state.ready = true;
  document.body.dataset.ready = '1';
  report('ready', names.join('\n'));
}, undefined, (err) => report('error', `cannot load the model: ${err && err.message ? err.message : err}`));

window.addEventListener('resize', () => {
  camera.aspect = view.clientWidth / view.clientHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(view.clientWidth, view.clientHeight);
});
