#!/usr/bin/env python
"""Per-step speed of our denoiser against a SinMDM-sized QnA denoiser, in one run
(DESIGN §11 "one denoiser step ≥ 1.0× the speed of a QnA denoiser at SinMDM's
published sizes").

The reference is built with our own code: ``motions_training.sinmdm.SinMDMModel`` (the
QnA stack of ``training/qna.py``) at SinMDM's published sizes — latent 128, 8 layers, 4
heads of width 32, 3-frame windows, FFN 4·128, step embedding 4·128 — on the Wuson
character's 37-joint features (225 channels in and out), random weights (seed 0; the
time of a step does not depend on the values). It is exported exactly as our graphs are
(``motions_export.bundle.export_graph``: dynamo, opset 18, IR 8, the safe-op check).

Timed, interleaved in rounds (every graph at every length in each round, the order
rotated per round), batch 1, ONNX Runtime with ``intra_op_num_threads = 2``,
``ORT_ENABLE_ALL``, median over all rounds:

- ``sinmdm_ref``: the reference, exported in this run;
- ``ours_shipped``: ``models/bundles/wuson-walk/denoiser.onnx`` as committed;
- ``ours_current``: the committed Wuson checkpoint (``models/characters/wuson-walk``)
  exported in this run by the code of this checkout (the same weights: it is the graph
  the next bundle export will ship); its largest difference to the shipped graph's
  output on the same inputs is printed, so a faster graph is shown to be the same function.

Printed: per-step medians, the speed ratio ours/SinMDM (= t_ref / t_ours, > 1 = ours
faster), the whole-sampler ratio (SinMDM's 1000 ancestral steps vs our default sampler's
step count), node counts (shipped and after ORT's optimiser), and the 2048² fp32 matmul
GFLOP/s measured in the same run (absolute times move with the machine's load; ratios are
what to compare, DESIGN §11).

Usage (from the repository root)::

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_vs_sinmdm.py            # ~2-4 min
    .venv/bin/python benchmarks/bench_vs_sinmdm.py --quick                       # ~30 s
    .venv/bin/python benchmarks/bench_vs_sinmdm.py --variant s4d1:joint_stride=4,dec_layers=1

``--variant`` also times the Wuson denoiser with ``TSDConfig`` fields changed (random
weights): what a cheaper function would cost, measured before anyone trains it.

Writes ``benchmarks/results/vs_sinmdm.json`` (``--quick``: a file in the temp dir). A
script, not a test: nothing here is timed by the test suite.
"""

from __future__ import annotations

import os

THREADS = 2
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = str(THREADS)

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BUNDLE = REPO / "models" / "bundles" / "wuson-walk"
CHARACTER_RUN = REPO / "models" / "characters" / "wuson-walk"
RESULTS = REPO / "benchmarks" / "results" / "vs_sinmdm.json"

#: SinMDM's published denoiser sizes (Raab et al. 2023): latent 128, 8 QnA layers, head
#: width 32 (4 heads), 3-frame windows; FFN and step embedding 4 × latent.
SINMDM_SIZES = dict(dim=128, blocks=8, heads=4, window=3, ffn=512, time_dim=512, drop_path=0.0)
SINMDM_STEPS = 1000  # SinMDM samples with the full ancestral chain

FULL = dict(frames=[60, 240, 960], rounds=6, reps={60: 12, 240: 8, 960: 4}, warmup=2, matmul_n=2048, matmul_reps=7)
QUICK = dict(frames=[16, 32], rounds=2, reps={16: 2, 32: 2}, warmup=1, matmul_n=512, matmul_reps=3)


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def matmul_gflops(n: int, reps: int) -> dict:
    """Median time and GFLOP/s of an n×n fp32 numpy matrix product (2·n³ FLOP)."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n), dtype=np.float32)
    b = rng.standard_normal((n, n), dtype=np.float32)
    a @ b
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        ts.append(time.perf_counter() - t0)
    med = float(np.median(ts))
    return {"n": n, "median_s": med, "gflops": 2.0 * n ** 3 / med / 1e9}


def export_reference(char_dim: int) -> bytes:
    """The SinMDM-sized QnA denoiser (x_s (B, F, char_dim), s (B,)) → x0, as ONNX bytes."""
    import torch

    from motions_export.bundle import _dims, export_graph
    from motions_training.qna import QnAConfig
    from motions_training.sinmdm import SinMDMModel

    torch.manual_seed(0)
    model = SinMDMModel(QnAConfig(in_dim=char_dim, out_dim=char_dim, **SINMDM_SIZES)).eval()
    batch, frames = _dims()
    g = torch.Generator().manual_seed(0)
    args = (torch.randn(2, 64, char_dim, generator=g), torch.tensor([10.0, 900.0]))
    ex = export_graph(model, args, ["x_s", "s"], ["x0"], {"x_s": {0: batch, 1: frames}, "s": {0: batch}},
                      name="sinmdm_ref")
    return ex.model.SerializeToString()


def _export_denoiser(model) -> bytes:
    """A ``TSDModel``'s denoise step exported as the bundles export it, as ONNX bytes."""
    import torch

    from motions_export.bundle import _dims, export_graph
    from motions_training.tsd_model import DENOISER_INPUTS, DENOISER_OUTPUTS, DenoiseGraph

    c = model.config.dim
    batch, frames = _dims()
    g = torch.Generator().manual_seed(0)
    args = (torch.randn(2, 64, model.config.char_dim, generator=g), torch.tensor([10.0, 900.0]),
            torch.randn(2, c, generator=g), torch.randn(2, c, generator=g), torch.ones(2, c), torch.tensor([1.0, 0.5]))
    ex = export_graph(DenoiseGraph(model).eval(), args, list(DENOISER_INPUTS), list(DENOISER_OUTPUTS),
                      {"x_s": {0: batch, 1: frames}, "s": {0: batch}, "f_p": {0: batch}, "mu": {0: batch},
                       "sigma": {0: batch}, "alpha": {0: batch}}, name="denoiser")
    return ex.model.SerializeToString()


def export_current() -> bytes:
    """The committed Wuson checkpoint's denoiser exported by this checkout's code."""
    from motions_export.bundle import load_run

    return _export_denoiser(load_run(CHARACTER_RUN).model)


def export_variant(overrides: dict) -> bytes:
    """The Wuson denoiser with ``TSDConfig`` fields replaced (e.g. ``joint_stride=4``;
    ``qna.blocks=4`` replaces a field of its ``QnAConfig``),
    random weights (seed 0; a step's time does not depend on the values) on the committed
    style model's D: what a cheaper function would cost, before anyone trains it."""
    import dataclasses

    import torch

    from motions_export.bundle import load_run
    from motions_runtime.formats import load_motion
    from motions_training.tsd_model import TSDModel

    cr = load_run(CHARACTER_RUN)
    cfg = cr.model.config
    qna = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("qna.")}
    if qna:
        cfg = dataclasses.replace(cfg, qna=dataclasses.replace(cfg.qna, **qna))
    cfg = dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if not k.startswith("qna.")})
    src = cr.info["source"]
    skeleton = load_motion(REPO / src["file"], src.get("animation")).skeleton
    torch.manual_seed(0)
    return _export_denoiser(TSDModel(cfg, skeleton.adjacency(), cr.style_model.decoder).eval())


def parse_variant(text: str) -> tuple[str, dict]:
    """``NAME:key=json,key=json`` (e.g. ``s4d1:joint_stride=4,dec_layers=1``) → (name, overrides)."""
    name, _, spec = text.partition(":")
    if not name or not spec:
        raise SystemExit(f"--variant {text!r}: expected NAME:key=value,key=value")
    out = {}
    for item in spec.split(","):
        k, _, v = item.partition("=")
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            raise SystemExit(f"--variant {text!r}: {v!r} is not a JSON value") from None
    return f"variant_{name}", out


def op_counts(blob: bytes, workdir: Path, name: str) -> dict:
    """Node counts by op type of the graph and of ORT's ENABLE_ALL-optimised graph."""
    import onnx
    import onnxruntime as ort

    from motions_runtime.onnx_session import Optimization, session_options

    so = session_options(Optimization.ALL, THREADS)
    opt = workdir / f"{name}_opt.onnx"
    so.optimized_model_filepath = os.fspath(opt)
    ort.InferenceSession(blob, sess_options=so, providers=["CPUExecutionProvider"])
    shipped = Counter(n.op_type for n in onnx.load_from_string(blob).graph.node)
    optimised = Counter(n.op_type for n in onnx.load(os.fspath(opt)).graph.node)
    return {"nodes": sum(shipped.values()), "nodes_optimised": sum(optimised.values()),
            "ops": dict(shipped.most_common()), "ops_optimised": dict(optimised.most_common())}


def feeds_for(name: str, frames: int, char_dim: int, c: int, rng: np.random.Generator) -> dict:
    x = rng.standard_normal((1, frames, char_dim)).astype(np.float32)
    s = np.array([500.0], np.float32)
    if name == "sinmdm_ref":
        return {"x_s": x, "s": s}
    return {"x_s": x, "s": s, "f_p": rng.standard_normal((1, c)).astype(np.float32),
            "mu": rng.standard_normal((1, c)).astype(np.float32), "sigma": np.ones((1, c), np.float32),
            "alpha": np.ones(1, np.float32)}


def timed_rounds(sessions: dict, cfg: dict, char_dim: int, c: int) -> dict:
    """Interleaved timing: in each round, every graph at every length (graph order rotated
    per round); returns ({name: {frames: [wall s per step, ...]}}, the same for the
    process's CPU time per step: both intra-op threads' work, ORT spinning off)."""
    names = list(sessions)
    times: dict = {n: {f: [] for f in cfg["frames"]} for n in names}
    cpu: dict = {n: {f: [] for f in cfg["frames"]} for n in names}
    rng = np.random.default_rng(0)
    feeds = {(n, f): feeds_for(n, f, char_dim, c, rng) for n in names for f in cfg["frames"]}
    for (n, f), fd in feeds.items():  # first-shape allocations out of the way
        for _ in range(cfg["warmup"]):
            sessions[n].run(None, fd)
    for r in range(cfg["rounds"]):
        order = names[r % len(names):] + names[:r % len(names)]
        for f in cfg["frames"]:
            for n in order:
                sess, fd = sessions[n], feeds[(n, f)]
                for _ in range(cfg["reps"][f]):
                    t0, c0 = time.perf_counter(), time.process_time()
                    sess.run(None, fd)
                    times[n][f].append(time.perf_counter() - t0)
                    cpu[n][f].append(time.process_time() - c0)
        print(f"[{_now()}] round {r + 1}/{cfg['rounds']} done, load {os.getloadavg()[0]:.2f}", file=sys.stderr,
              flush=True)
    return times, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny settings, for debugging the script")
    ap.add_argument("--out", type=Path, default=None, help="results JSON (default benchmarks/results/vs_sinmdm.json)")
    ap.add_argument("--frames", type=int, nargs="+", default=None, help="clip lengths (default 60 240 960)")
    ap.add_argument("--rounds", type=int, default=None, help="interleaved rounds (default 6)")
    ap.add_argument("--current-onnx", type=Path, default=None,
                    help="use this export of the committed checkpoint (made by export_current with this checkout) "
                         "instead of exporting it again")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:key=value,...",
                    help="also time the Wuson denoiser with these TSDConfig fields changed (random weights), "
                         "e.g. s4d1:joint_stride=4,dec_layers=1 (repeatable)")
    ap.add_argument("--ref-onnx", type=Path, default=None,
                    help="use this export of the reference (made by export_reference) instead of exporting it again")
    args = ap.parse_args(argv)
    cfg = dict(QUICK if args.quick else FULL)
    if args.frames:
        cfg["frames"] = list(args.frames)
        cfg["reps"] = {f: max(2, 2000 // f) for f in args.frames}
    if args.rounds:
        cfg["rounds"] = args.rounds
    out = args.out or (Path(tempfile.gettempdir()) / "bench_vs_sinmdm_quick.json" if args.quick else RESULTS)

    import onnxruntime as ort
    import torch

    from motions_runtime.diffusion import DEFAULT_SAMPLER_STEPS, DEFAULT_SAMPLER
    from motions_runtime.onnx_session import Optimization, session_options

    torch.set_num_threads(THREADS)
    res: dict = {"command": " ".join(["python", "benchmarks/bench_vs_sinmdm.py"] + list(argv if argv is not None else sys.argv[1:])),
                 "started": _now(), "load_before": [round(x, 2) for x in os.getloadavg()], "config": cfg,
                 "sinmdm_sizes": SINMDM_SIZES, "threads": THREADS,
                 "versions": {"numpy": np.__version__, "torch": torch.__version__, "onnxruntime": ort.__version__}}
    blobs = {"ours_shipped": (BUNDLE / "denoiser.onnx").read_bytes()}
    t0 = time.perf_counter()
    blobs["ours_current"] = args.current_onnx.read_bytes() if args.current_onnx else export_current()
    import onnx

    x_in = onnx.load_from_string(blobs["ours_current"]).graph.input
    char_dim = x_in[0].type.tensor_type.shape.dim[2].dim_value
    c = x_in[2].type.tensor_type.shape.dim[1].dim_value
    blobs["sinmdm_ref"] = args.ref_onnx.read_bytes() if args.ref_onnx else export_reference(char_dim)
    res["variants"] = {}
    for text in args.variant:
        name, overrides = parse_variant(text)
        blobs[name] = export_variant(overrides)
        res["variants"][name] = overrides
    res["export_s"] = time.perf_counter() - t0
    res["char_dim"], res["c"] = char_dim, c
    with tempfile.TemporaryDirectory() as td:
        res["graphs"] = {n: op_counts(b, Path(td), n) for n, b in blobs.items()}
    def opts():
        so = session_options(Optimization.ALL, THREADS)
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")  # CPU time = work, not spinning
        return so

    sessions = {n: ort.InferenceSession(b, sess_options=opts(), providers=["CPUExecutionProvider"])
                for n, b in blobs.items()}
    # same function: shipped vs current on the same inputs (two lengths)
    rng = np.random.default_rng(1)
    diffs = []
    for f in (37, cfg["frames"][-1]):
        fd = feeds_for("ours_current", f, char_dim, c, rng)
        a, = sessions["ours_shipped"].run(None, fd)
        b, = sessions["ours_current"].run(None, fd)
        diffs.append(float(np.max(np.abs(a - b))))
    res["max_abs_diff_current_vs_shipped"] = max(diffs)

    res["matmul_before"] = matmul_gflops(cfg["matmul_n"], cfg["matmul_reps"])
    times, cpu = timed_rounds(sessions, cfg, char_dim, c)
    res["matmul_after"] = matmul_gflops(cfg["matmul_n"], cfg["matmul_reps"])
    res["finished"] = _now()
    res["load_after"] = [round(x, 2) for x in os.getloadavg()]
    rows = []
    for f in cfg["frames"]:
        med = {n: float(np.median(times[n][f])) for n in times}
        cmed = {n: float(np.median(cpu[n][f])) for n in cpu}
        row = {"frames": f, "median_s": med, "median_cpu_s": cmed, "n": len(times["sinmdm_ref"][f])}
        for n in ["ours_shipped", "ours_current"] + list(res["variants"]):
            row[f"speed_{n}_over_ref"] = med["sinmdm_ref"] / med[n]
            row[f"cpu_speed_{n}_over_ref"] = cmed["sinmdm_ref"] / cmed[n]
            row[f"sampler_{n}_vs_ref1000"] = SINMDM_STEPS * med["sinmdm_ref"] / (DEFAULT_SAMPLER_STEPS * med[n])
        # spread: the ratio per round (median within each round)
        per_round = []
        k = cfg["reps"][f]
        for r in range(cfg["rounds"]):
            sl = slice(r * k, (r + 1) * k)
            per_round.append(float(np.median(times["sinmdm_ref"][f][sl]) / np.median(times["ours_current"][f][sl])))
        row["speed_current_over_ref_per_round"] = per_round
        rows.append(row)
    res["rows"] = rows
    res["default_sampler"] = {"sampler": DEFAULT_SAMPLER, "steps": DEFAULT_SAMPLER_STEPS}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, out)
    print(markdown(res))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def markdown(res: dict) -> str:
    L = [f"Run {res['started']} → {res['finished']}; load average before {res['load_before']}, after "
         f"{res['load_after']}. Matmul {res['matmul_before']['n']}² fp32 (numpy): "
         f"{res['matmul_before']['gflops']:.0f} GFLOP/s before the timed rounds, "
         f"{res['matmul_after']['gflops']:.0f} after. ORT {res['versions']['onnxruntime']}, "
         f"{res['threads']} intra-op threads, batch 1, ENABLE_ALL; {res['config']['rounds']} interleaved rounds.",
         "",
         f"Current export vs shipped graph, same inputs: max |Δ| = {res['max_abs_diff_current_vs_shipped']:.1e}.",
         "",
         "| frames | SinMDM-sized ref ms | ours shipped ms | ours current ms | speed shipped / ref | "
         "speed current / ref | current / ref per round | by CPU time: shipped / ref, current / ref "
         "| default sampler vs SinMDM 1000 steps (current) |",
         "|---:|---:|---:|---:|---:|---:|---|---|---:|"]
    d = res["default_sampler"]
    for r in res["rows"]:
        m = r["median_s"]
        L.append(f"| {r['frames']} | {1e3 * m['sinmdm_ref']:.1f} | {1e3 * m['ours_shipped']:.1f} "
                 f"| {1e3 * m['ours_current']:.1f} | ×{r['speed_ours_shipped_over_ref']:.2f} "
                 f"| ×{r['speed_ours_current_over_ref']:.2f} "
                 f"| {' '.join(f'{x:.2f}' for x in r['speed_current_over_ref_per_round'])} "
                 f"| ×{r['cpu_speed_ours_shipped_over_ref']:.2f}, ×{r['cpu_speed_ours_current_over_ref']:.2f} "
                 f"| ×{r['sampler_ours_current_vs_ref1000']:.1f} ({d['sampler']}, {d['steps']} steps) |")
    if res.get("variants"):
        L += ["", "| variant (TSDConfig fields changed, random weights) | "
              + " | ".join(f"{r['frames']} frames: speed / ref, by CPU time" for r in res["rows"]) + " |",
              "|---|" + "---|" * len(res["rows"])]
        for n, ov in res["variants"].items():
            L.append(f"| {n[len('variant_'):]}: " + ", ".join(f"{k}={v}" for k, v in ov.items()) + " | "
                     + " | ".join(f"×{r[f'speed_{n}_over_ref']:.2f}, ×{r[f'cpu_speed_{n}_over_ref']:.2f}"
                                  for r in res["rows"]) + " |")
    L.append("")
    L.append("| graph | nodes | after ORT ENABLE_ALL | top ops (shipped) |")
    L.append("|---|---:|---:|---|")
    for n, g in res["graphs"].items():
        top = ", ".join(f"{k} {v}" for k, v in list(g["ops"].items())[:8])
        L.append(f"| {n} | {g['nodes']} | {g['nodes_optimised']} | {top} |")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
