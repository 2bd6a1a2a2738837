"""How far the shipped int8 prompt encoders are from the torch fp32 reference (docs/encoders.md).

    python benchmarks/encoder_parity.py [--bundle models/bundles/wuson-walk] [--json OUT]

Text: cosine of the shipped ``text_encoder.onnx`` (ORT) to all-MiniLM-L6-v2 in torch fp32 over
every style phrase (training and held-out) and a few free prompts. Retrieval: the bundle's
style bank with its phrase vectors from each encoder (``motions_export.rebank``), queried by
each encoder's own z: top-1 style agreement between the two, the style-code (f_p) cosine of
the two lookups, and the top-1 accuracy of held-out paraphrases under each. Image: ConSE
vectors and top-1 ImageNet class of the int8 vs the fp32 graph (torch) on scikit-learn's
sample photos and smooth random images.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

FREE_PROMPTS = ["an old man walking", "a zombie", "a sad person walking", "a proud soldier marching",
                "someone sneaking around", "a drunk stumbling home", "a happy bouncy walk", "a robot"]


class _Torch:
    """torch fp32 MiniLM with the runtime TextEncoder's interface (embed, dim)."""

    dim = 384

    def __init__(self):
        from motions_training.encoders import MiniLMEfficientNetEncoder

        self.enc = MiniLMEfficientNetEncoder()

    def embed(self, texts):
        return self.enc.encode_text(list(texts))


def main(argv: list[str] | None = None) -> int:
    import torch

    from motions_export.encoders_export import _parity_images, class_phrases
    from motions_export.rebank import bank_with_labels, load_bank
    from motions_runtime import bundle as B
    from motions_runtime import prompts as PR
    from motions_runtime.paths import shipped_encoders_dir
    from motions_runtime.prompt_encoding import TextEncoder
    from motions_training.encoders import ImageEncoderModule
    from motions_training.style_ops import STYLES

    ap = argparse.ArgumentParser()
    ap.add_argument("--bundle", type=Path, default=Path("models/bundles/wuson-walk"))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    enc = B.load_encoders_manifest(shipped_encoders_dir())
    int8, fp32 = TextEncoder.from_encoders(enc, threads=1), _Torch()

    # ---- text
    held = [(p, n) for n, st in STYLES.items() for p in st.held_out_labels]
    train = [(p, n) for n, st in STYLES.items() for p in st.labels]
    queries = [p for p, _ in train + held] + FREE_PROMPTS
    za, zb = int8.embed(queries), fp32.embed(queries)
    cos = np.sum(za * zb, axis=1)

    # ---- retrieval on the bundle's bank, each encoder with its own phrase vectors
    m = B.verify_bundle(args.bundle)
    bank = load_bank(m.file(m.style_bank["file"]))
    bank_a, _ = bank_with_labels(bank, int8)
    bank_b, _ = bank_with_labels(bank, fp32)
    k, temp = int(m.style_bank["k"]), float(m.style_bank["temperature"])
    top_a = [bank_a.nearest_styles(z, 1)[0][0] for z in za]
    top_b = [bank_b.nearest_styles(z, 1)[0][0] for z in zb]
    agree = float(np.mean([a == b for a, b in zip(top_a, top_b)]))
    fp_cos = [float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
              for a, b in ((bank_a.lookup(x, k, temp)[0], bank_b.lookup(y, k, temp)[0]) for x, y in zip(za, zb))]
    n_train = len(train)
    held_true = [n for _, n in held]
    acc_a = float(np.mean([t == p for t, p in zip(held_true, top_a[n_train:n_train + len(held)])]))
    acc_b = float(np.mean([t == p for t, p in zip(held_true, top_b[n_train:n_train + len(held)])]))

    # ---- image (ConSE with each encoder's own class table)
    import onnxruntime as ort

    image = ImageEncoderModule.from_pretrained().eval()
    sess = ort.InferenceSession(str(enc.image_encoder), providers=["CPUExecutionProvider"])
    emb_a = np.load(enc.class_text_emb)
    emb_b = fp32.embed(class_phrases())
    imgs = np.concatenate(list(_parity_images(np.random.default_rng(1)).values()))
    x = PR.image_to_input(imgs)
    pa = sess.run(None, {"image": x})[0]
    with torch.no_grad():
        pb = image(torch.from_numpy(x)).numpy()
    ca, cb = PR.conse(pa, emb_a, PR.CONSE_K), PR.conse(pb, emb_b, PR.CONSE_K)
    icos = np.sum(ca * cb, axis=1) / (np.linalg.norm(ca, axis=1) * np.linalg.norm(cb, axis=1))

    res = {
        "text": {"queries": len(queries), "min_cosine": float(cos.min()), "mean_cosine": float(cos.mean()),
                 "worst": queries[int(np.argmin(cos))]},
        "retrieval": {"bundle": str(args.bundle), "queries": len(queries), "top1_agreement": agree,
                      "f_p_min_cosine": float(min(fp_cos)), "f_p_mean_cosine": float(np.mean(fp_cos)),
                      "held_out_top1_int8": acc_a, "held_out_top1_fp32": acc_b, "held_out": len(held),
                      "disagreements": [(q, a, b) for q, a, b in zip(queries, top_a, top_b) if a != b]},
        "image": {"images": len(imgs), "conse_min_cosine": float(icos.min()), "conse_mean_cosine": float(icos.mean()),
                  "top1_class_agreement": float(np.mean(pa.argmax(1) == pb.argmax(1)))},
        "files_mb": {f: round((enc.path / f).stat().st_size / 1e6, 2) for f in enc.files},
    }
    text = json.dumps(res, indent=1)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
