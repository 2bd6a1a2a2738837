#!/usr/bin/env python
"""Match strength of prompts to the bundled style banks: the measurements behind
``style_bank.WEAK_MATCH`` / ``TYPICAL_MATCH`` (text, image, video) and
``WEAK_MOTION_MATCH`` / ``TYPICAL_MOTION_MATCH`` (motion), docs/style-embedding.md
"Match strength".

Every prompt goes through the runtime's own path (``PromptEncoder.encode``: the shipped
text encoder, the bundle's style encoder for motion) and its ``StyleCode.report``:

- text, in the bank: every training phrase of every style (the manifest's
  ``style_bank.phrases``, ``training/style_ops.py`` ``STYLES[...].labels``);
- text, held out: the two held-out paraphrases of every style (``held_out_labels``, never
  trained on, docs/style-library.md);
- text, off-topic: fixed gibberish and off-topic strings ("asdfgh qwerty", "the quarterly
  tax report", "blue", "zxcv", ...), 20 word salads of 3-5 off-topic words and 10 random
  letter strings (``numpy.random.default_rng(0)``);
- images (context, not calibration): the two scikit-learn sample photos;
- motion, human: the bundled human clips (``data/human``: BVH, DeepMimic) and the humanoid
  glTF characters' first clip;
- motion, not motion: random joint rotations (10 seeds, the DeepMimic walk's length; those
  the runtime refuses as not human, ``ImplausibleMotionError``, are counted, not scored),
  and for context the walk's first pose held still.

Usage (from the repository root; about 40 s on 2 shared cores for the three bundles)::

    .venv/bin/python benchmarks/style_match.py

Prints a Markdown table per bundle and writes ``benchmarks/results/style_match.json``.
"""

from __future__ import annotations

import json
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np

OFF_TOPIC = ["asdfgh qwerty", "the quarterly tax report", "blue", "zxcv", "hello", "lorem ipsum dolor sit amet",
             "a spreadsheet of invoices", "the weather tomorrow", "qwertyuiop", "xkcd 927", "how to bake bread",
             "a red car", "1234", "!!!", "purple monkey dishwasher", "banana keyboard lamp seventeen"]
WORDS = ["invoice", "banana", "keyboard", "lamp", "tax", "spreadsheet", "cloud", "seventeen", "purple", "router",
         "carpet", "teapot", "galaxy", "printer", "violin", "broccoli", "mortgage", "satellite", "pencil", "yogurt",
         "volcano", "umbrella", "algebra", "battery", "cactus", "envelope", "glacier", "harbor", "marble", "oxygen"]
HUMAN_GLTF = ["data/characters/zeroad/human_male_spearman.glb", "data/characters/bcn_epileptic/BCN_Epileptic.glb"]


def off_topic(rng: np.random.Generator) -> list[str]:
    """The fixed strings, 20 word salads and 10 random letter strings."""
    salads = [" ".join(rng.choice(WORDS, size=int(rng.integers(3, 6)), replace=False)) for _ in range(20)]
    letters = np.array(list("abcdefghijklmnopqrstuvwxyz"))
    rand = ["".join(rng.choice(letters, size=int(rng.integers(4, 9)))) + " " +
            "".join(rng.choice(letters, size=int(rng.integers(3, 8)))) for _ in range(10)]
    return OFF_TOPIC + salads + rand


def summary(values: list[float]) -> dict:
    a = np.asarray(values, np.float64)
    return {"n": int(a.size), "min": round(float(a.min()), 3), "median": round(float(np.median(a)), 3),
            "max": round(float(a.max()), 3)}


def motion_prompts(tmp: Path) -> tuple[list[Path], list[Path], Path]:
    """(human clip files, random-rotation BVHs, the still-pose BVH)."""
    from motions_runtime.formats.bvh import write_bvh
    from motions_runtime.formats.deepmimic import read_deepmimic
    from motions_runtime.paths import project_path
    from motions_runtime.retarget import retarget_to_canonical

    human = sorted(project_path("data/human").glob("*/*.bvh"))
    human += sorted(project_path("data/human/deepmimic").glob("humanoid3d_*.txt"))
    human += [project_path(p) for p in HUMAN_GLTF]
    walk = retarget_to_canonical(read_deepmimic(project_path("data/human/deepmimic/humanoid3d_walk.txt")))
    noise = []
    for seed in range(10):
        q = np.random.default_rng(seed).normal(size=walk.local_rot.shape)
        p = tmp / f"random_rotations_{seed}.bvh"
        write_bvh(p, walk.replace(local_rot=(q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)))
        noise.append(p)
    still = tmp / "still_pose.bvh"
    write_bvh(still, walk.replace(local_rot=np.repeat(walk.local_rot[:1], walk.num_frames, 0),
                                  root_pos=np.repeat(walk.root_pos[:1], walk.num_frames, 0)))
    return human, noise, still


def measure(bundle: Path, tmp: Path) -> dict:
    from motions_runtime.bundle import load_bundle_manifest
    from motions_runtime.errors import FormatError
    from motions_runtime.prompt_encoding import Prompt, PromptEncoder
    from motions_training.style_ops import STYLES

    pe = PromptEncoder(load_bundle_manifest(bundle))
    phrases = pe.manifest.style_bank["phrases"]
    assert {s: list(v) for s, v in phrases.items()} == {s: list(op.labels) for s, op in STYLES.items()}, \
        "the bank's phrases are not style_ops' labels"

    def text_rows(items: list[tuple[str | None, str]]) -> list[dict]:
        rows = []
        for style, t in items:
            r = pe.encode(Prompt.text(t)).report
            rows.append({"prompt": t, "style": style, "match": round(r.match, 4), "top": r.styles[0][0],
                         "weak": r.weak})
        return rows

    train = text_rows([(s, t) for s, op in STYLES.items() for t in op.labels])
    held = text_rows([(s, t) for s, op in STYLES.items() for t in op.held_out_labels])
    off = text_rows([(None, t) for t in off_topic(np.random.default_rng(0))])
    images = []
    try:
        import sklearn.datasets

        for name in ("flower.jpg", "china.jpg"):
            r = pe.encode(Prompt.image(Path(sklearn.datasets.__file__).parent / "images" / name)).report
            images.append({"prompt": name, "match": round(r.match, 4), "top": r.styles[0][0], "weak": r.weak})
    except ImportError:
        pass
    human, noise, still = motion_prompts(tmp)

    def motion_rows(paths: list[Path]) -> list[dict]:
        rows = []
        for p in paths:
            try:
                r = pe.encode(Prompt.motion(p)).report
            except FormatError as e:  # refused before the encoder (ImplausibleMotionError): no report
                rows.append({"prompt": p.name, "refused": e.problem})
                continue
            rows.append({"prompt": p.name, "match": round(r.match, 4), "top": r.styles[0][0], "weak": r.weak})
        return rows

    return {"bundle": bundle.name, "text_train": train, "text_held_out": held, "text_off_topic": off,
            "image": images, "motion_human": motion_rows(human), "motion_random": motion_rows(noise),
            "motion_still": motion_rows([still])}


def dumps(obj, indent: str = "") -> str:
    """JSON with one line per prompt row (dicts and lists of containers spread over lines)."""
    if isinstance(obj, dict) and any(isinstance(v, (dict, list)) for v in obj.values()):
        inner = ",\n".join(f"{indent} {json.dumps(k)}: {dumps(v, indent + ' ')}" for k, v in obj.items())
        return "{\n" + inner + "\n" + indent + "}" + ("\n" if not indent else "")
    if isinstance(obj, list) and obj and isinstance(obj[0], (dict, list)):
        return "[\n" + ",\n".join(indent + " " + dumps(v, indent + " ") for v in obj) + "\n" + indent + "]"
    return json.dumps(obj)


def main(argv: list[str] | None = None) -> int:
    from motions_runtime.paths import project_path
    from motions_runtime.style_bank import TYPICAL_MATCH, TYPICAL_MOTION_MATCH, WEAK_MATCH, WEAK_MOTION_MATCH
    from motions_runtime.stylize import list_bundles

    logging.basicConfig(level=logging.ERROR)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for bundle in list_bundles([project_path("models/bundles")]):
            res = measure(bundle, Path(tmp))
            results.append(res)
            print(f"\n### {res['bundle']}  (WEAK_MATCH {WEAK_MATCH}, TYPICAL_MATCH {TYPICAL_MATCH}, "
                  f"WEAK_MOTION_MATCH {WEAK_MOTION_MATCH}, TYPICAL_MOTION_MATCH {TYPICAL_MOTION_MATCH})\n")
            print("| prompts | n | match min | median | max | weak | top style right |")
            print("|---|---|---|---|---|---|---|")
            for key in ("text_train", "text_held_out", "text_off_topic", "image", "motion_human", "motion_random",
                        "motion_still"):
                refused = [r for r in res[key] if "refused" in r]
                rows = [r for r in res[key] if "refused" not in r]
                if refused:
                    print(f"| {key}: refused as not human (ImplausibleMotionError) | {len(refused)} | | | | | |")
                if not rows:
                    continue
                s = summary([r["match"] for r in rows])
                right = [r["top"] == r["style"] for r in rows if r.get("style")]
                acc = f"{sum(right)}/{len(right)}" if right else "-"
                print(f"| {key} | {s['n']} | {s['min']:.3f} | {s['median']:.3f} | {s['max']:.3f} | "
                      f"{sum(r['weak'] for r in rows)} | {acc} |")
                res[key + "_summary"] = s
            weak_held = [r for r in res["text_held_out"] if r["weak"]]
            print("\nheld-out paraphrases under WEAK_MATCH: " + "; ".join(
                f"{r['prompt']!r} ({r['style']} -> {r['top']}, {r['match']:.3f})" for r in weak_held))
            print("highest off-topic: " + "; ".join(f"{r['prompt']!r} {r['match']:.3f}" for r in sorted(
                res["text_off_topic"], key=lambda r: -r["match"])[:3]))
    out = project_path("benchmarks/results/style_match.json")
    from motions_runtime.fileio import atomic_write_text

    atomic_write_text(out, dumps({"command": "benchmarks/style_match.py", "bundles": results}))
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
