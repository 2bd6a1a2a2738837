"""``motions-runtime``: the torch-free command line.

    motions-runtime data [--root DIR]      list the bundled characters and clips, and their bundles
    motions-runtime stylize CHAR (--style TEXT | --style-motion F | --style-image F |
                    --style-video F) -o OUT.glb|OUT.bvh [--engine auto|matching|diffusion] [options]
                                           add stylized animations (a trained bundle, else matching);
                                           CHAR: .glb/.gltf, or a BVH, DeepMimic or egg motion file
    motions-runtime info BUNDLE            what a bundle is for, its skeleton, files, parity
    motions-runtime preview FILE [--clip NAME] -o sheet.png|anim.gif   look at clips
    motions-runtime view FILE.glb          a local page playing every clip (three.js, no network)
    motions-runtime web [--build DIR]      stylize in the browser (onnxruntime-web; docs/web.md)

Every subcommand parses its arguments and calls one documented function; only this module
prints.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from motions_runtime.errors import MotionsError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="motions-runtime", description="Stylize skeletal character animation (torch-free runtime).")
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("data", help="list the bundled characters and motion clips")
    d.add_argument("--root", type=Path, default=None, help="data folder (default: the bundled data or $MOTIONS_DATA)")

    s = sub.add_parser("stylize", help="add stylized animations to a character (numpy + onnxruntime)",
                       description="Sample new animations of a character in the style of a prompt and write a copy "
                                   "of the character with them added (the original animations are kept).")
    s.add_argument("character", type=Path,
                   help="the character: a .glb / .gltf, or a motion file (.bvh, DeepMimic .txt, .egg / .egg.pz)")
    s.add_argument("--bundle", type=Path, default=None,
                   help="the character's bundle (default: the bundle in $MOTIONS_MODELS or the shipped bundles "
                        "whose skeleton matches the character)")
    s.add_argument("--engine", choices=["auto", "matching", "diffusion"], default="auto",
                   help="diffusion: a trained bundle's model; matching: GenMM patch matching over the character's "
                        "own clip in the prompt's style profile (no training, seconds); auto (default): diffusion "
                        "where a bundle fits, else matching")
    s.add_argument("--clip", default=None, metavar="NAME",
                   help="matching engine: the character's animation to vary (default: its walk, run, trot or "
                        "flight, else its longest)")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--style", metavar="TEXT", help="a text prompt, e.g. 'an old man'")
    g.add_argument("--style-motion", metavar="FILE", help="a human motion clip (BVH, glTF, DeepMimic, egg)")
    g.add_argument("--style-image", metavar="FILE", help="an image (anything Pillow reads)")
    g.add_argument("--style-video", metavar="FILE", help="a video or animated image (GIF, MP4, ...)")
    s.add_argument("--alpha", type=float, default=None,
                   help="0 = content only .. 1 = fully stylized (default: bundle's; matching engine: 1)")
    s.add_argument("--guidance", type=float, default=None,
                   help="classifier-free guidance on the style: 1 = none, >1 = stronger style at twice the cost per "
                        "step (default: bundle's)")
    n = s.add_mutually_exclusive_group()
    n.add_argument("--seconds", type=float, default=None, help="clip length in seconds")
    n.add_argument("--frames", type=int, default=None, help="clip length in frames (default: 2x the training clip)")
    s.add_argument("--steps", type=int, default=None, help="sampling steps (default: bundle's; DDPM: all)")
    s.add_argument("--sampler", choices=["ddim", "ddpm", "dpmpp_2m"], default=None, help="sampler (default: bundle's)")
    s.add_argument("--eta", type=float, default=None, help="DDIM stochasticity (default: bundle's)")
    s.add_argument("--init", choices=["noise", "matching"], default="noise",
                   help="diffusion: start each chain from pure noise (default) or from a matching-engine variation "
                        "of the bundle's training clip, partly noised (keeps its rhythm; docs/notebook.md)")
    s.add_argument("--strength", type=float, default=None,
                   help="with --init matching: how far the variation is noised, in (0, 1] (default 0.5)")
    s.add_argument("--motion-traits", choices=["transfer", "nearest"], default="transfer",
                   help="matching engine, --style-motion: carry the clip's own measured traits onto a biped "
                        "(transfer, default; needs a bank with a trait table: --bundle of a non-commercial bundle) "
                        "or take the style its lookup reached (nearest)")
    s.add_argument("--seed", type=int, default=0, help="random seed (same seed, same output bytes; default 0)")
    s.add_argument("--variations", type=int, default=1, help="how many clips to add (default 1)")
    s.add_argument("--name", default=None, help="animation base name; clips are NAME_0, NAME_1, ... "
                                               "(default: stylized_<slug of the prompt>)")
    s.add_argument("--in-place", action="store_true", help="no horizontal root motion (= --root-motion in-place)")
    s.add_argument("--root-motion", choices=["keep", "in-place", "bake"], default="keep",
                   help="root motion of the written clips: keep (as sampled, default), in-place (none), bake (the "
                        "travel the planted feet imply)")
    s.add_argument("--loop", action="store_true",
                   help="make seamless loops in the sampler (the clip is denoised as a circle; one extra closing frame)")
    s.add_argument("--plant-feet", action=argparse.BooleanOptionalAction, default=True,
                   help="lock the feet in contact with two-bone IK where the character has feet (default: on)")
    s.add_argument("--encoders", type=Path, default=None,
                   help="prompt encoders dir (default: $MOTIONS_ENCODERS, else the shipped encoders)")
    s.add_argument("--noise-in", type=Path, default=None, metavar="X_T.npy",
                   help="start from this initial noise x_T, a (variations, frames, features) .npy; its shape "
                        "sets --variations and --frames (to compare another client on the same noise)")
    s.add_argument("--noise-out", type=Path, default=None, metavar="X_T.npy",
                   help="save the initial noise x_T used (float64 (variations, frames, features) .npy)")
    s.add_argument("-o", "--out", type=Path, required=True,
                   help="output .glb (a glTF character: its copy with the new animations; a motion file: a skeleton "
                        "GLB with its clips and the new ones) or .bvh (OUT.bvh, or OUT_0.bvh, ... for several "
                        "variations); never the input")
    s.add_argument("--fps", type=float, default=None,
                   help="frame rate of the written clips (default: the input's own; a glTF copy keeps the "
                        "model's key times)")
    s.add_argument("--allow-external", action="store_true",
                   help="let a .glb read the buffer / image files its uris name (inside its folder; a .gltf always "
                        "reads its own); every external file read is listed")
    s.add_argument("--bvh", type=Path, default=None, help="also write BVH: OUT_0.bvh, OUT_1.bvh, ... "
                                                          "(the name itself for one variation)")
    s.add_argument("--expect-bundle-sha256", metavar="HEX", default=None,
                   help="refuse the bundle unless its id (sha256 of its manifest.json, see `info`) is HEX")

    i = sub.add_parser("info", help="describe a bundle")
    i.add_argument("bundle", type=Path, help="a bundle directory")
    _add_preview_parser(sub)
    w = sub.add_parser("view", help="play every animation of a .glb in a local browser page (no network)",
                       description="Serve a page on 127.0.0.1 (a free port) that plays the file's animations on its "
                                   "mesh: clip pickers, a second copy beside the first (source vs generated), "
                                   "play/pause, scrubbing, speed and a skeleton overlay. Ctrl-C stops it.")
    w.add_argument("file", type=Path, help="a .glb file (e.g. what stylize wrote)")
    w.add_argument("--port", type=int, default=0, help="port (default: a free one)")
    w.add_argument("--no-browser", action="store_true", help="do not open a browser, only print the address")
    web = sub.add_parser("web", help="a page that stylizes a character in the browser (onnxruntime-web; no network)",
                         description="Serve the web app (clients/web) on 127.0.0.1: pick a bundled character or drop "
                                     "a .glb, type a prompt, watch source and result side by side, download the .glb. "
                                     "Everything runs in the page (docs/web.md). Ctrl-C stops it.")
    web.add_argument("--port", type=int, default=8765, help="port (default 8765; 0: a free one)")
    web.add_argument("--no-browser", action="store_true", help="do not open a browser, only print the address")
    web.add_argument("--build", type=Path, default=None, metavar="DIR",
                     help="instead of serving, copy the site into DIR (new or empty) for any static host")
    return p


def _add_preview_parser(sub) -> None:
    from motions_runtime.render import VIEWS

    v = sub.add_parser("preview", help="draw clips into a contact sheet (.png) or an animation (.gif)",
                       description="Draw the clips of a motion file (the skinned mesh of a .glb, else the "
                                   "skeleton): a .png contact sheet with one row per clip, or a .gif with the "
                                   "clips side by side.")
    v.add_argument("file", type=Path, help="a motion file (.glb/.gltf, .bvh, DeepMimic .txt, .egg)")
    v.add_argument("--clip", action="append", default=None, metavar="NAME",
                   help="a clip to draw (repeatable; default: every clip, at most 8)")
    v.add_argument("-o", "--out", type=Path, required=True, help="output .png/.jpg (sheet) or .gif/.webp (animation)")
    v.add_argument("--frames", type=int, default=8, help="poses per row of a sheet (default 8)")
    v.add_argument("--size", type=int, default=None, help="cell size in pixels (default 200 sheet, 240 animation)")
    v.add_argument("--view", choices=VIEWS, default="three-quarter", help="camera (default three-quarter)")
    v.add_argument("--skeleton", action="store_true", help="draw the skeleton over the mesh")
    v.add_argument("--no-mesh", action="store_true", help="draw the skeleton only")
    v.add_argument("--fps", type=float, default=None, help="animation frame rate (default: the clip's, at most 30)")


def _prompt(args):
    from motions_runtime.prompt_encoding import Prompt

    if args.style is not None:
        return Prompt.text(args.style)
    if args.style_motion is not None:
        return Prompt.motion(args.style_motion)
    if args.style_image is not None:
        return Prompt.image(args.style_image)
    return Prompt.video(args.style_video)


def _cmd_stylize(args) -> int:
    """``stylize`` in a scope that records the external files the character's glTF reads
    (a .glb reads none unless --allow-external), then lists them."""
    from motions_runtime.formats.gltf.container import external_files

    with external_files(allow_glb=args.allow_external) as ext:
        rc = _stylize_in_scope(args)
    for f in ext.read:
        print(f"read external file {f}")
    return rc


def _stylize_in_scope(args) -> int:
    from motions_runtime.formats.character import check_fps
    from motions_runtime.progress import ProgressBar
    from motions_runtime.stylize import (StylizeError, check_outputs_writable, default_name, output_paths,
                                         stylize, write_outputs)

    prompt = _prompt(args)
    noise = None
    if args.noise_in is not None:
        import numpy as np

        try:
            noise = np.load(args.noise_in, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise MotionsError(f"{args.noise_in}: cannot read the initial noise: {e}") from None
        if noise.ndim != 3:
            raise MotionsError(f"{args.noise_in}: initial noise must be (variations, frames, features), got {noise.shape}")
        if args.seconds is not None or (args.frames not in (None, noise.shape[1])) or \
                (args.variations not in (1, noise.shape[0])):
            raise MotionsError(f"{args.noise_in}: its shape {noise.shape} sets the variations and frames; "
                               f"drop --seconds / --frames / --variations or make them agree")
        args.variations, args.frames = int(noise.shape[0]), int(noise.shape[1])

    def save_noise(x_t) -> None:
        if args.noise_out is not None:
            import numpy as np

            np.save(args.noise_out, x_t, allow_pickle=False)

    if args.variations < 1:
        raise StylizeError(f"--variations must be >= 1, got {args.variations}")
    output_paths(args.character, args.out, args.bvh, args.variations)  # fail before any work
    check_fps(args.fps, args.out)
    name = args.name if args.name is not None else default_name(prompt)
    if not name.strip():
        raise StylizeError("--name is empty")
    # writable folders, valid names, no clash with the character's animations: before sampling
    check_outputs_writable(args.character, args.out, args.bvh, [f"{name}_{i}" for i in range(args.variations)])
    bars: list[ProgressBar] = []

    def progress(done: int, total: int) -> None:  # the bar starts with the first sampling step
        if not bars:
            bars.append(ProgressBar("sampling", total, unit="step"))
        bars[0].update(done, total)

    try:
        motions = stylize(args.character, args.bundle, prompt, frames=args.frames, seconds=args.seconds,
                          variations=args.variations,
                          seed=args.seed, alpha=args.alpha, steps=args.steps, sampler=args.sampler, eta=args.eta,
                          guidance=args.guidance, in_place=args.in_place, encoders_dir=args.encoders,
                          progress=progress, noise=noise, on_noise=save_noise if args.noise_out is not None else None,
                          expect_bundle_sha256=args.expect_bundle_sha256,
                          plant_feet=args.plant_feet, root_motion=args.root_motion, loop=args.loop,
                          on_style=lambda code: _print_style(prompt, code), engine=args.engine, clip=args.clip,
                          on_engine=lambda choice: print(choice.describe(), flush=True), init=args.init,
                          strength=args.strength, motion_traits=args.motion_traits)
    finally:
        for bar in bars:
            bar.close()
    written = write_outputs(args.character, motions, args.out, name=name, bvh_path=args.bvh, fps=args.fps)
    args.written = written  # whole from here on: an interrupt now says so (main)
    m = _written_clip(args, motions[0], written[0], f"{name}_0")
    print(f"wrote {written[0]}: {len(motions)} animation(s) {', '.join(f'{name}_{i}' for i in range(len(motions)))} "
          f"of {m.num_frames} frames at {m.fps:g} fps ({m.duration:.2f} s), prompt {prompt.describe()}")
    for p in written[1:]:
        print(f"wrote {p}")
    return 0


def _written_clip(args, first, path: Path, name: str):
    """The first clip as written (its frames and rate, for the line ``stylize`` prints): as
    sampled in a glTF copy, resampled to ``--fps``, or read back from the BVH or skeleton GLB
    written at the input's own rate."""
    from motions_runtime.formats import load_motion
    from motions_runtime.formats.character import is_gltf

    if args.fps is not None:
        return first.resample(args.fps)
    if is_gltf(args.character) and path.suffix.lower() == ".glb":
        return first
    return load_motion(path, name if path.suffix.lower() == ".glb" else None)


def _print_style(prompt, code) -> None:
    """The one line of what the prompt reached (stdout) and, for a weak match, one warning
    (stderr), printed before sampling starts."""
    from motions_runtime.prompt_encoding import PromptKind

    r = code.report
    if r is None:  # a bundle whose style encoder has no proj output
        return
    motion = prompt.kind is PromptKind.MOTION
    if r.basis == "traits":
        print(f"style: {r.describe()} ({prompt.describe()}, recognised by its measured traits: "
              f"{r.distance:.2f} SD from the labelled takes of {r.styles[0][0]})", flush=True)
        return
    where = "nearest bank styles, " if motion else ""
    print(f"style: {r.describe()} ({prompt.describe()}, {where}match {r.match:.2f})", flush=True)
    if r.weak:
        typical = "the bundled human clips" if motion else "a training phrase"
        print(f"motions-runtime: warning: the {prompt.kind.value} prompt matches no style well (best {r.match:.2f}, "
              f"weak below {r.weak_below:.2f}, {typical} typically {r.typical:.2f}): the output may not show it",
              file=sys.stderr, flush=True)


def _fmt_bytes(n: int | None) -> str:
    if n is None:
        return "missing"
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def _cmd_info(args) -> int:
    from motions_runtime.stylize import bundle_info

    if not (args.bundle / "manifest.json").exists():
        raise MotionsError(f"{args.bundle / 'manifest.json'}: missing (not a bundle directory?); `motions-runtime data` "
                           f"names each character's bundle, `motions-export bundle RUN --out DIR` makes one")
    info = bundle_info(args.bundle)
    ch = info["character"]
    sk = info["skeleton"]
    names = sk["names"]
    shown = ", ".join(names[:6]) + (f", ... ({len(names) - 8} more) ..., " + ", ".join(names[-2:]) if len(names) > 8
                                    else (", " + ", ".join(names[6:]) if len(names) > 6 else ""))
    print(f"bundle     {info['name']}  ({info['path']})")
    print(f"id         sha256 {info['id']} (of manifest.json; pin it with --expect-bundle-sha256)")
    lic = ch.get("license")
    print(f"license    {lic if isinstance(lic, str) else 'MIT (exported before bundles named their license)'}")
    print(f"for        {ch.get('source_file')}, animation {ch.get('animation')!r}, {ch.get('source_frames')} frames "
          f"at {info['fps']:g} fps; default output {2 * int(ch.get('source_frames') or 0)} frames")
    print(f"skeleton   {sk['joints']} joints, roots {sk['roots']}: {shown}")
    print(f"features   {info['feature_dim']} per frame (6-D rotation per joint + vx, vz, y), "
          f"length unit {info['length_unit']:.6g}")
    sd = info["sampler_defaults"]
    sch = info["schedule"]
    print(f"sampling   {sd['sampler']} {sd['steps']} steps, eta {sd['eta']:g}, alpha {sd['alpha']:g}, "
          f"guidance {sd['guidance']:g}; "
          f"{sch.get('kind')} schedule of {sch.get('num_steps')} steps, predicts {info['prediction']}")
    sb = info["style_bank"]
    print(f"style bank {sb.get('entries')} entries, k {sb.get('k')}, temperature {sb.get('temperature')}: "
          f"{', '.join(sb['styles'][:12])}{' ...' if len(sb['styles']) > 12 else ''}")
    print(f"encoders   sha256 {info['encoders'].get('sha256')} (text dim {info['encoders'].get('text_dim')})")
    print("graphs")
    # informative fields the schema check does not constrain are shown as they are
    io = lambda ts: ", ".join(f"{t.get('name')} {t.get('shape')}" if isinstance(t, dict) else repr(t)  # noqa: E731
                              for t in (ts if isinstance(ts, list) else []))
    for g, s in info["graphs"].items():
        print(f"  {g:<18} {str(s.get('file')):<24} {_fmt_bytes(s.get('bytes')):>9}  opset {s.get('opset')}, "
              f"IR {s.get('ir_version')}: ({io(s.get('inputs'))}) -> ({io(s.get('outputs'))})")
    print(f"files      {len(info['files'])} files, {_fmt_bytes(info['total_bytes'])} in all")
    for rel, n in info["files"].items():
        print(f"  {rel:<28} {_fmt_bytes(n):>9}")
    parity = info["parity"]
    print("parity     torch vs ONNX Runtime, max abs error" + ("" if parity else ": none recorded"))
    for k, v in parity.items():
        if isinstance(v, dict) and isinstance(v.get("max_abs"), (int, float)):
            cases = [c for c, x in v.items() if isinstance(x, dict)]
            extra = f"  ({', '.join(cases)})" if cases else ""
            print(f"  {k:<18} {v['max_abs']:.2e}{extra}")
        else:
            print(f"  {k:<18} {v}")
    print(f"created by {info['created_by']}, format version {info['format_version']}")
    if info["integrity"] != "ok":
        raise MotionsError(f"integrity check failed: {info['integrity']}")
    print(f"integrity  ok (sha256 of {len(info['files']) - 1} files)")
    return 0


def _cmd_preview(args) -> int:
    from motions_runtime.preview import preview
    from motions_runtime.progress import ProgressBar

    bar = ProgressBar("drawing", unit="frame", delay=2.0)
    try:
        out = preview(args.file, args.out, clips=args.clip, frames=args.frames, size=args.size, view=args.view,
                      skeleton=args.skeleton, mesh=not args.no_mesh, fps=args.fps, progress=bar.update)
    finally:
        bar.close()
    print(f"wrote {out}")
    return 0


def _cmd_view(args) -> int:
    from motions_runtime.view import ViewServer, serve_until_interrupted

    return serve_until_interrupted(ViewServer(args.file, port=args.port), str(args.file), not args.no_browser)


def _cmd_data(args) -> int:
    from motions_runtime.catalog import bundled_data_dir, list_data

    from motions_runtime.paths import DATA_ENV

    root = args.root or bundled_data_dir()
    try:
        found = root.is_dir()
    except OSError:  # e.g. a name too long for the file system
        found = False
    if not found:
        raise MotionsError(f"{root}: data folder not found" + ("" if args.root else f" (${DATA_ENV})"))
    skipped: list[tuple[str, str]] = []
    lib = logging.getLogger("motions_runtime")
    level = lib.level
    if not args.verbose:  # readers warn about every dropped channel; a listing needs none of that
        lib.setLevel(logging.ERROR)
    try:
        rows = list_data(root, skipped)
    finally:
        lib.setLevel(level)  # main() may run in-process (tests, engines): leave logging as it was
    w = max([len(r.file) for r in rows] + [4])
    c = max([len(r.clip) for r in rows] + [4])
    b = max([len(r.bundle or "") for r in rows] + [len("bundle")])
    print(f"{'file':<{w}}  {'kind':<9}  {'clip':<{c}}  {'joints':>6}  {'frames':>6}  {'fps':>6}  {'seconds':>7}  "
          f"{'bundle':<{b}}".rstrip())
    for r in rows:
        shown = r.bundle or ("-" if r.kind == "character" else "")
        print(f"{r.file:<{w}}  {r.kind:<9}  {r.clip:<{c}}  {r.joints:>6}  {r.frames:>6}  {r.fps:>6.1f}  "
              f"{r.seconds:>7.2f}  {shown:<{b}}".rstrip())
    print(f"{len(rows)} clips in {len({r.file for r in rows})} files under {root}")
    chars = {r.file: r.bundle for r in rows if r.kind == "character"}
    if chars:
        n = sum(1 for v in chars.values() if v)
        print(f"{n} of {len(chars)} characters have a trained bundle (column bundle); the others stylize with the "
              f"matching engine, and `motions-train character FILE --animation CLIP --out RUN` then "
              f"`motions-export bundle RUN --out DIR` trains one")
    for f, why in skipped:
        print(f"motions-runtime: skipped {f}: {why}", file=sys.stderr)
    return 0


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``finally`` blocks remove temporary files."""


#: set as ``main``'s ``finally`` starts: its work is done (or failed with its one line), so a
#: SIGTERM from then on takes the signal's default action, as it will once the old handler is back
_FINISHING = [False]


def _on_sigterm(signum, frame):
    if _FINISHING[0]:
        import os
        import signal

        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    # nothing before the try calls a function, so a signal arriving once main has started
    # is the one line below (Python acts on a signal after a call or at a function's start)
    old = args = stdout_errors = errstate = None
    entered = reconfigure = False
    _FINISHING[0] = False
    try:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            old = signal.signal(signal.SIGTERM, _on_sigterm)
        # file names are bytes: one that is not UTF-8 (a lone surrogate here) is printed as it is
        stdout_errors = getattr(sys.stdout, "errors", None)
        reconfigure = stdout_errors == "strict" and hasattr(sys.stdout, "reconfigure")
        if reconfigure:
            sys.stdout.reconfigure(errors="surrogateescape")
        # numbers from a hostile file may overflow on the way to the check that refuses them:
        # the refusal is the one line the user sees, not numpy's warning before it
        errstate = np.errstate(over="ignore", invalid="ignore", divide="ignore")
        errstate.__enter__()
        entered = True
        args = _parser().parse_args(argv)
        logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                            format="%(levelname)s %(name)s: %(message)s")
        if args.command == "data":
            return _cmd_data(args)
        if args.command == "stylize":
            return _cmd_stylize(args)
        if args.command == "info":
            return _cmd_info(args)
        if args.command == "preview":
            return _cmd_preview(args)
        if args.command == "view":
            return _cmd_view(args)
        if args.command == "web":  # the subcommand's handler: motions_runtime.web.command
            from motions_runtime.web import command
            return command(args)
    except MotionsError as e:
        print(f"motions-runtime: error: {_one_line(e)}{_environment_note(str(e))}", file=sys.stderr)
        return 2
    except OSError as e:  # the output disk, a closed pipe, ...: one line, no traceback
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"motions-runtime: error: {where}{e.strerror or e}{_environment_note(str(e))}", file=sys.stderr)
        return 2
    except MemoryError:
        print("motions-runtime: error: out of memory (see the limits in docs/reliability.md)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"motions-runtime: interrupted; {_outputs_left(args)}", file=sys.stderr)
        return 130
    except Terminated:
        print(f"motions-runtime: terminated; {_outputs_left(args)}", file=sys.stderr)
        return 143
    finally:
        _FINISHING[0] = True  # no call before it: a SIGTERM from here on is the default action
        if entered:
            errstate.__exit__(None, None, None)
        if old is not None:
            import signal

            signal.signal(signal.SIGTERM, old)
        if reconfigure:
            sys.stdout.reconfigure(errors=stdout_errors)
    return 1


def _environment_note(message: str) -> str:
    """`` (environment: $MOTIONS_MAX_JOINTS='7', ...)``: the runtime's variables that are set
    and that ``message`` does not name already, so that an error a setting caused names it."""
    import os

    from motions_runtime import limits, paths

    names = sorted({v for v, _, _ in limits._FROM_ENV.values()} | {paths.MODELS_ENV, paths.ENCODERS_ENV, paths.DATA_ENV})
    set_ = [f"${n}={os.environ[n][:40]!r}" for n in names if os.environ.get(n, "").strip() and n not in message]
    return f" (environment: {', '.join(set_)})" if set_ else ""


def _outputs_left(args) -> str:
    """What an interrupted command leaves: ``no output written``, or the outputs it had
    written whole before the signal came (``stylize`` records them in ``args.written``)."""
    written = getattr(args, "written", None)
    return f"wrote {', '.join(str(p) for p in written)} before that" if written else "no output written"


def _one_line(e: BaseException) -> str:
    """The message on one line, with control characters shown escaped."""
    msg = str(e)
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in msg)


if __name__ == "__main__":
    raise SystemExit(main())
