// The noise schedule, the timestep pairs and the sampler loop (docs/engine-integration.md §5),
// for node and the browser. The denoiser is a callback: this module runs no graph.
import { ClientError } from "./npy.mjs";

/** ᾱ_t for t = 0..T-1 (Float64Array T) of a manifest's `schedule` (§5.1). */
export function alphaBar(schedule) {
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

/** The K (t, t_prev) pairs of a T-step schedule, t_prev = -1 last (§5.2). */
export function pairs(T, K) {
  const ts = [];
  for (let i = 0; i < K; i++) ts.push(roundHalfEven(K === 1 ? T - 1 : (T - 1) - (T - 1) * i / (K - 1)));
  const out = [];
  for (let i = 0; i < K; i++) out.push([ts[i], i + 1 < K ? ts[i + 1] : -1]);
  return out;
}

/** The sampler of `sampler_defaults` this client runs: "dpmpp_2m" or "ddim" (eta 0); else ClientError. */
export function checkSampler(sd) {
  const dpm = sd.sampler === "dpmpp_2m";  // DPM-Solver++(2M), §5.3
  if (!(dpm || (sd.sampler === "ddim" && sd.eta === 0))) {
    throw new ClientError("this client runs DDIM with eta = 0 or DPM-Solver++(2M) only");
  }
  return dpm;
}

/**
 * The sampler loop (§5.3): K denoiser calls from x_T to x̂0.
 * @param denoise async (x_s: Float32Array (B·F·D), t: number) -> x0 (B·F·D, float32)
 * @param ab alphaBar(schedule); @param steps the (t, t_prev) pairs; @param noise x_T (B·F·D)
 * @param dpm DPM-Solver++(2M) if true, else DDIM (eta 0)
 * @param onStep optional (done, total) after each step
 * @returns Float64Array (B·F·D): the normalised features x̂0 (kept in float64 between steps)
 */
export async function sample(denoise, ab, steps, noise, dpm, onStep = null) {
  let x = Float64Array.from(noise);
  const lam = (a) => 0.5 * (Math.log(a) - Math.log1p(-a));  // half log-SNR
  let prev = null;  // DPM-Solver++: [x0, h] of the last step
  let done = 0;
  for (const [t, tp] of steps) {
    const x0 = await denoise(Float32Array.from(x), t);
    done++;
    if (onStep) await onStep(done, steps.length);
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
  return x;
}
