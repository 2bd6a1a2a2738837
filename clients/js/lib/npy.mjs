// numpy .npy and .npz (numpy's savez: stored members) readers on bytes, for node and the browser.
//
//   parseNpy(bytes: Uint8Array) -> {shape: number[], data: Float32Array | Float64Array | string[]}
//   readNpz(bytes: Uint8Array, where = "npz") -> {name: parseNpy result}

export class ClientError extends Error {}

const LATIN1 = new TextDecoder("latin1");
const UTF8 = new TextDecoder("utf-8");

function view(bytes) {
  return new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
}

/** One .npy array: little-endian float32 / float64 (C order) or fixed-width unicode (<U). */
export function parseNpy(bytes) {
  const dv = view(bytes);
  if (bytes.length < 10 || dv.getUint32(0, false) !== 0x934e554d) throw new ClientError("not a .npy file");
  const major = bytes[6];
  const hlen = major === 1 ? dv.getUint16(8, true) : dv.getUint32(8, true);
  const start = major === 1 ? 10 : 12;
  const header = LATIN1.decode(bytes.subarray(start, start + hlen));
  const descr = /'descr':\s*'([^']+)'/.exec(header)[1];
  if (/'fortran_order':\s*True/.test(header)) throw new ClientError("fortran-order .npy is not supported");
  const shapeStr = /'shape':\s*\(([^)]*)\)/.exec(header)[1];
  const shape = shapeStr.split(",").map((s) => s.trim()).filter((s) => s).map(Number);
  const n = shape.reduce((a, b) => a * b, 1);
  const body = bytes.subarray(start + hlen);
  const copy = (nbytes) => {  // an aligned copy of the first nbytes of the body
    if (body.length < nbytes) throw new ClientError(`.npy body holds ${body.length} bytes, the header says ${nbytes}`);
    return body.slice(0, nbytes).buffer;
  };
  if (descr === "<f4") return { shape, data: new Float32Array(copy(4 * n)) };
  if (descr === "<f8") return { shape, data: new Float64Array(copy(8 * n)) };
  const u = /^<U(\d+)$/.exec(descr);
  if (u) {  // fixed-width UTF-32LE strings
    const w = Number(u[1]);
    const bv = view(body);
    const out = [];
    for (let i = 0; i < n; i++) {
      let s = "";
      for (let j = 0; j < w; j++) {
        const cp = bv.getUint32((i * w + j) * 4, true);
        if (cp === 0) break;
        s += String.fromCodePoint(cp);
      }
      out.push(s);
    }
    return { shape, data: out };
  }
  throw new ClientError(`unsupported .npy dtype ${descr}`);
}

/** The members of a numpy .npz (a zip of stored, uncompressed .npy files; zip64 headers). */
export function readNpz(bytes, where = "npz") {
  const dv = view(bytes);
  const out = {};
  let off = 0;
  while (off + 30 <= bytes.length && dv.getUint32(off, true) === 0x04034b50) {
    const method = dv.getUint16(off + 8, true);
    let csize = dv.getUint32(off + 18, true);
    const nlen = dv.getUint16(off + 26, true);
    const xlen = dv.getUint16(off + 28, true);
    const name = UTF8.decode(bytes.subarray(off + 30, off + 30 + nlen));
    const extra = bytes.subarray(off + 30 + nlen, off + 30 + nlen + xlen);
    if (csize === 0xffffffff) {  // zip64 extended information: uncompressed, compressed sizes (8 bytes each)
      const ev = view(extra);
      for (let e = 0; e + 4 <= extra.length;) {
        const id = ev.getUint16(e, true), size = ev.getUint16(e + 2, true);
        if (id === 0x0001) csize = Number(ev.getBigUint64(e + 4 + 8, true));
        e += 4 + size;
      }
    }
    if (method !== 0) throw new ClientError(`${where}: member ${name} is compressed (method ${method})`);
    const dataStart = off + 30 + nlen + xlen;
    out[name.replace(/\.npy$/, "")] = parseNpy(bytes.subarray(dataStart, dataStart + csize));
    off = dataStart + csize;
  }
  return out;
}
