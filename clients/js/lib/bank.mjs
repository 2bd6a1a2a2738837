// Bundle and encoders metadata and the style-bank lookup (docs/engine-integration.md §1, §4.4),
// for node and the browser.

/** Canonical JSON: keys sorted, separators "," and ":", non-ASCII as \uXXXX (§1). */
export function canonicalJson(v) {
  if (v === null || typeof v !== "object") {
    const s = JSON.stringify(v);
    return typeof v === "string" ? s.replace(/[\u007f-\uffff]/g, (c) => "\\u" + c.charCodeAt(0).toString(16).padStart(4, "0")) : s;
  }
  if (Array.isArray(v)) return "[" + v.map(canonicalJson).join(",") + "]";
  const keys = Object.keys(v).sort();
  return "{" + keys.map((k) => canonicalJson(k) + ":" + canonicalJson(v[k])).join(",") + "}";
}

/** The UTF-8 bytes whose sha256 is the encoders' id: their manifest without parity and created_by (§1). */
export function encodersIdBytes(m) {
  const core = {};
  for (const [k, v] of Object.entries(m)) if (k !== "parity" && k !== "created_by") core[k] = v;
  return new TextEncoder().encode(canonicalJson(core));
}

/** A manifest's `files` entry that is not a plain relative path inside its folder, else null. */
export function badManifestPath(rel) {
  return rel.startsWith("/") || rel.split("/").includes("..") ? rel : null;
}

function unit(v) {
  const n = Math.max(Math.hypot(...v), 1e-8);
  return v.map((x) => x / n);
}

/**
 * Style code of a text-space embedding z (384) from the bank (§4.4): the softmax (at
 * `temperature`) over the k best cosines mixes the rows of f_p, mu, sigma (C each).
 * @param bank readNpz of style_bank.npz: proj, label (S, 384), f_p, mu, sigma (S, C), styles (S), text_weight ()
 * @returns {{f_p: number[], mu: number[], sigma: number[], nearest: [string, number][]}}
 */
export function lookup(bank, z, k, temperature) {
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
