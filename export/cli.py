"""``motions-export``: build the runtime's ONNX files (DESIGN §8).

    motions-export encoders [--out DIR] [--force]         rebuild the shipped prompt encoders: check
                                                          they are reproduced, or write them to DIR
    motions-export bundle RUN --out BUNDLE [--encoders DIR] [--name NAME] [--force]
                                                          one trained character run → a bundle
    motions-export rebank BUNDLE [--encoders DIR]         recompute a bundle's style bank with the
                                                          encoders the runtime runs (in place)

Each subcommand parses its arguments and calls one documented function
(:func:`motions_export.encoders_export.export_encoders`,
:func:`motions_export.bundle.export_bundle`); torch and onnx are imported only there.
Only this module prints.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from motions_runtime.errors import MotionsError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="motions-export", description="Export ONNX graphs for the motions runtime.")
    p.add_argument("-v", "--verbose", action="store_true", help="log the exporter's messages")
    p.add_argument("--threads", type=int, default=None, help="torch and ONNX Runtime threads (default: theirs)")
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("encoders", help="rebuild the shipped prompt encoders (text, image, class-name embeddings)",
                       description="Rebuild the frozen text and image prompt encoders from torch (fp32 export, int8 "
                                   "weights, parity) and check that the build reproduces the shipped files "
                                   "(encoders/, package motions_encoders); fails naming every file that differs. "
                                   "With --out, write the build there instead (a developer changing the encoders "
                                   "writes encoders/ with --force, then runs `motions-export rebank` on every bundle).")
    e.add_argument("--out", type=Path, default=None,
                   help="write the build into this directory (default: only compare with the shipped encoders)")
    e.add_argument("--force", action="store_true", help="replace an existing --out directory that differs")

    r = sub.add_parser("rebank", help="recompute a bundle's style bank with the encoders the runtime runs",
                       description="Recompute the phrase vectors of a bundle's style bank with the encoders' text "
                                   "graph, point the bundle at those encoders (encoders.sha256) and update its "
                                   "file hashes, in place. Needs no training run.")
    r.add_argument("bundle", type=Path, nargs="+", help="bundle directories")
    r.add_argument("--encoders", type=Path, default=None,
                   help="the encoders directory (default: $MOTIONS_ENCODERS, else the shipped encoders)")
    r.add_argument("--library-phrases", action="store_true",
                   help="take each style's phrases from the style library as it is now (default: the phrases the "
                        "bundle was banked with)")

    b = sub.add_parser("bundle", help="export a trained character run as a runtime bundle",
                       description="Export a `motions-train character` run: style_encoder.onnx, "
                                   "canonical_decoder.onnx, denoiser.onnx, style_bank.npz and manifest.json, "
                                   "each graph checked against the ONNX rules and compared with torch.")
    b.add_argument("run", type=Path, help="the character run directory (config.json, model.safetensors, prompts.npz)")
    b.add_argument("--out", type=Path, required=True, help="the bundle directory to create")
    b.add_argument("--encoders", type=Path, default=None,
                   help="the encoders directory the bundle refers to (default: $MOTIONS_ENCODERS, else the "
                        "shipped encoders)")
    b.add_argument("--name", default=None, help="bundle name (default: <source>-<animation>)")
    b.add_argument("--force", action="store_true", help="replace an existing bundle directory")
    return p


def _quiet_torch(verbose: bool) -> None:
    """torch's exporter warns about every optional library it does not find (torchvision),
    and onnxscript's optimiser logs every rewrite (a page per graph under a CLI that logs at
    INFO, as ``motions-train character --bundle`` does); torch configures its loggers on
    import, so this runs after the import."""
    if not verbose:
        for name in ("torch.onnx", "onnxscript", "onnx_ir"):
            logging.getLogger(name).setLevel(logging.ERROR)


def _progress():
    start = time.perf_counter()

    def say(msg: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {msg}", flush=True)

    return say, start


def _size(n: int) -> str:
    return f"{n / 1e6:.2f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


def _cmd_encoders(args) -> int:
    from motions_export.encoders_export import export_encoders

    _quiet_torch(args.verbose)
    say, start = _progress()
    m = export_encoders(args.out, force=args.force, threads=args.threads, progress=say)
    what = "reproduced the shipped encoders" if args.out is None else "encoders written"
    print(f"{what} in {m.path} ({time.perf_counter() - start:.1f} s), id {m.sha256}")
    for f in sorted(m.files):
        print(f"  {f:22s} {_size((m.path / f).stat().st_size)}")
    for g, rec in m.parity.items():
        shown = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in rec.items()
                          if not isinstance(v, dict))
        print(f"  parity {g:18s} {shown}")
    return 0


def _cmd_rebank(args) -> int:
    from motions_export.rebank import rebank

    for b in args.bundle:
        m = rebank(b, args.encoders, library_phrases=args.library_phrases)
        print(f"rebanked {m.path}: encoders {m.encoders['sha256'][:12]}..., style_bank.npz {m.files['style_bank.npz'][:12]}...")
    return 0


def ship_bundle(run: Path, out: Path, *, encoders: Path | None = None, name: str | None = None, force: bool = False,
                threads: int | None = None, verbose: bool = False):
    """``export_bundle`` of ``run`` into ``out`` with its progress and summary printed (the
    bundle's files and parity): what ``motions-export bundle`` and ``motions-train character
    --bundle`` show. Returns the bundle's ``Manifest``."""
    from motions_export.bundle import export_bundle

    _quiet_torch(verbose)
    say, start = _progress()
    m = export_bundle(run, out, encoders=encoders, name=name, force=force, threads=threads, progress=say)
    print(f"bundle {m.name!r} in {m.path} ({time.perf_counter() - start:.1f} s); encoders {m.encoders['sha256'][:12]}...")
    for f in sorted(m.files):
        print(f"  {f:24s} {_size((m.path / f).stat().st_size)}")
    for g, rec in m.parity.items():
        print(f"  parity {g:18s} max abs error {rec['max_abs']:.2e}")
    return m


def _cmd_bundle(args) -> int:
    ship_bundle(args.run, args.out, encoders=args.encoders, name=args.name, force=args.force, threads=args.threads,
                verbose=args.verbose)
    return 0


def main(argv: list[str] | None = None) -> int:
    from motions_training.cli import missing_extra

    try:
        return _main(argv)
    except ImportError as e:  # the export extras are not installed: one line, no traceback
        line = missing_extra(e, "motions-export", "export")
        if line is None:
            raise
        print(line, file=sys.stderr)
        return 2


def _main(argv: list[str] | None) -> int:
    import torch  # noqa: F401  every subcommand needs the export extras (rebank too, through bundle.py)

    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    try:
        if args.command == "encoders":
            return _cmd_encoders(args)
        if args.command == "bundle":
            return _cmd_bundle(args)
        if args.command == "rebank":
            return _cmd_rebank(args)
    except MotionsError as e:
        print(f"motions-export: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("motions-export: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
