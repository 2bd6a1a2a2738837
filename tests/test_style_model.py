"""Stage 1 networks (training/style_model.py): E, D, τΩ, the head, configs, checkpoints,
cost, and ONNX export (paper §3.1, Eq. 1, 3, 7)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from motions_runtime.canonical import CANONICAL_JOINTS, N_OMEGA  # noqa: E402
from motions_runtime.errors import FormatError, MotionsError  # noqa: E402
from motions_training import style_model as sm  # noqa: E402
from motions_training.style_model import (  # noqa: E402
    CONFIGS,
    CanonicalDecoderConfig,
    StyleEncoderConfig,
    StyleModel,
    StyleModelConfig,
    load_checkpoint,
    save_checkpoint,
)

torch.set_num_threads(1)
FEAT = 147


def tiny(**decoder_changes) -> StyleModel:
    torch.manual_seed(0)
    cfg = CONFIGS["tiny"]
    if decoder_changes:
        cfg = dataclasses.replace(cfg, decoder=dataclasses.replace(cfg.decoder, **decoder_changes))
    return StyleModel(cfg).eval()


# ----------------------------------------------------------------------------- graph


def test_canonical_token_adjacency():
    a = sm.canonical_token_adjacency()
    assert a.shape == (N_OMEGA, N_OMEGA) and a.dtype == np.float32
    np.testing.assert_allclose(a, a.T)
    tok = {n: i - 1 for i, n in enumerate(CANONICAL_JOINTS) if i > 0}
    # parent links survive, the pelvis's children are linked to each other
    assert a[tok["l_knee"], tok["l_hip"]] > 0 and a[tok["head"], tok["neck"]] > 0
    assert a[tok["l_hip"], tok["r_hip"]] > 0 and a[tok["l_hip"], tok["spine1"]] > 0
    assert a[tok["l_knee"], tok["r_knee"]] == 0 and a[tok["l_hand"], tok["head"]] == 0
    # connected: some power of Â has no zero entry
    reach = np.linalg.matrix_power((a > 0).astype(np.int64), N_OMEGA)
    assert np.all(reach > 0)
    model = tiny()
    np.testing.assert_allclose(model.tau_omega.gcl.adjacency.numpy(), a)


# ----------------------------------------------------------------------------- shapes


@pytest.mark.parametrize("t", [1, 7, 60, 240])
@pytest.mark.parametrize("b", [1, 3])
def test_encoder_decoder_head_shapes(b, t):
    model = tiny()
    c = model.config.dim
    x = torch.randn(b, t, FEAT)
    with torch.no_grad():
        f_p, f_m, mu, sigma = model.encoder(x)
        f_omega = model.decoder(f_p, f_m)
        out = model(x)
    assert f_p.shape == (b, c) and f_m.shape == (b, t, c)
    assert mu.shape == (b, c) and sigma.shape == (b, c) and bool(torch.all(sigma > 0))
    assert f_omega.shape == (b, t, N_OMEGA, c)
    assert model.decoder.head(f_omega).shape == (b, t, FEAT)
    assert model.reconstruct(x).shape == (b, t, FEAT)
    assert out.x_hat.shape == (b, t, FEAT) and out.f_omega.shape == (b, t, N_OMEGA, c)
    assert model.encoder.project_text(f_p).shape == (b, 384)
    assert torch.isfinite(out.x_hat).all()


def test_cpu_config_runs_on_a_240_frame_window():
    torch.manual_seed(0)
    model = StyleModel(CONFIGS["cpu"]).eval()
    with torch.no_grad():
        out = model(torch.randn(1, 240, FEAT))
    assert out.x_hat.shape == (1, 240, FEAT) and out.f_omega.shape == (1, 240, N_OMEGA, 64)


def test_sigma_is_positive_even_for_extreme_style_features():
    model = tiny()
    mu, sigma = model.encoder.style_embedding(torch.randn(4, 16) * 1e3)
    assert bool(torch.all(sigma >= 1e-4)) and torch.isfinite(mu).all()


def test_head_writes_feature_layout_order():
    model = tiny()
    dec = model.decoder
    f = torch.randn(2, 3, N_OMEGA, 16)
    with torch.no_grad():
        y = dec.head(f)
        root = dec.root_head(f.mean(dim=2))
        joints = dec.joint_head(f)
    torch.testing.assert_close(y[..., :6], root[..., :6])              # pelvis rotation
    torch.testing.assert_close(y[..., 6:12], joints[:, :, 0])          # token 0 = l_hip
    torch.testing.assert_close(y[..., 6 * 23:6 * 24], joints[:, :, 22])  # r_hand
    torch.testing.assert_close(y[..., 144:], root[..., 6:])            # vx, vz, y


# ----------------------------------------------------------------------------- properties


def test_encoder_is_sensitive_to_frame_order():
    model = tiny()
    torch.manual_seed(1)
    x = torch.randn(1, 30, FEAT)
    perm = torch.randperm(30)
    with torch.no_grad():
        f_p, f_m, _, _ = model.encoder(x)
        g_p, g_m, _, _ = model.encoder(x[:, perm])
    # a bag of frames would give the same f_p and permuted f_m
    assert float((f_p - g_p).abs().max()) > 1e-3
    assert float((f_m[:, perm] - g_m).abs().max()) > 1e-3


def test_decoder_frame_depends_only_on_its_key_window():
    torch.manual_seed(0)
    for w in (0, 2):
        model = tiny(window=w)
        f_p, f_m = torch.randn(1, 16), torch.randn(1, 12, 16)
        t = 5
        with torch.no_grad():
            ref = model.decoder(f_p, f_m)
            far = f_m.clone()
            far[:, t + w + 1] += torch.randn(16)          # just outside frame t's window
            near = f_m.clone()
            near[:, t + w] += torch.randn(16)             # at its edge
            out_far = model.decoder(f_p, far)
            out_near = model.decoder(f_p, near)
        torch.testing.assert_close(out_far[:, t], ref[:, t])
        assert float((out_near[:, t] - ref[:, t]).abs().max()) > 1e-4
        # the style feature reaches every frame
        with torch.no_grad():
            other = model.decoder(f_p + torch.randn(16), f_m)
        assert float((other - ref).abs().amin(dim=(0, 2, 3)).min()) > 0


def test_decoder_queries_once_in_eval_are_the_per_frame_queries_of_training():
    """In eval, D's first self-attention runs once on the frame-independent queries and the
    cross-attention broadcasts them; in training every (sample, frame) has its own
    copy. Without dropout the two are one function, with or without the absolute time code."""
    for absolute_time in (False, True):
        d = tiny(dropout=0.0).decoder
        g = torch.Generator().manual_seed(3)
        f_p, f_m = torch.randn(2, d.config.dim, generator=g), torch.randn(2, 11, d.config.dim, generator=g)
        with torch.no_grad():
            once = d.eval()(f_p, f_m, absolute_time=absolute_time)
            per_frame = d.train()(f_p, f_m, absolute_time=absolute_time)
        assert once.shape == per_frame.shape == (2, 11, N_OMEGA, d.config.dim)
        torch.testing.assert_close(once, per_frame, rtol=1e-5, atol=1e-6)


def test_decoder_without_style_key_ignores_f_p():
    model = tiny(use_style_key=False)
    f_p, f_m = torch.randn(2, 16), torch.randn(2, 9, 16)
    with torch.no_grad():
        torch.testing.assert_close(model.decoder(f_p, f_m), model.decoder(torch.randn(2, 16), f_m))


def test_padding_mask_matches_the_cropped_clip():
    model = tiny()
    torch.manual_seed(2)
    x = torch.randn(2, 20, FEAT)
    pad = torch.zeros(2, 20, dtype=torch.bool)
    pad[1, 13:] = True
    x[1, 13:] = 100.0                                    # garbage in padded frames
    with torch.no_grad():
        out = model(x, pad)
        crop = model(x[1:, :13])
        full = model(x[:1])
    for name in ("f_p", "mu", "sigma"):
        torch.testing.assert_close(getattr(out, name)[1], getattr(crop, name)[0],
                                   rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.x_hat[1, :13], crop.x_hat[0], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(out.x_hat[0], full.x_hat[0], rtol=1e-4, atol=1e-5)


def test_reconstruct_is_adain_then_head():
    model = tiny()
    x = torch.randn(2, 8, FEAT)
    with torch.no_grad():
        out = model(x)
        from motions_training.nets import adain
        expected = model.decoder.head(adain(out.f_omega, out.mu, out.sigma))
    torch.testing.assert_close(out.x_hat, expected)


def test_training_step_reaches_every_parameter():
    torch.manual_seed(0)
    model = StyleModel(CONFIGS["tiny"]).train()
    out = model(torch.randn(2, 10, FEAT))
    loss = out.x_hat.square().mean() + model.encoder.project_text(out.f_p).square().mean()
    loss.backward()
    no_grad = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.any()]
    assert no_grad == []


# ----------------------------------------------------------------------------- configs


def test_config_round_trip_and_validation():
    for name, cfg in CONFIGS.items():
        d = json.loads(json.dumps(cfg.to_dict()))
        assert StyleModelConfig.from_dict(d) == cfg, name
        assert cfg.encoder.in_dim == cfg.decoder.feature_dim == FEAT
    assert CONFIGS["paper"].dim == 512
    with pytest.raises(MotionsError):
        StyleEncoderConfig.from_dict({**CONFIGS["tiny"].encoder.to_dict(), "bogus": 1})
    with pytest.raises(MotionsError):
        StyleEncoderConfig(dim=30, heads=4)
    with pytest.raises(MotionsError):
        CanonicalDecoderConfig(num_tokens=24)
    with pytest.raises(MotionsError):
        StyleModelConfig(StyleEncoderConfig(dim=32), CanonicalDecoderConfig(dim=64))
    with pytest.raises(MotionsError):
        StyleModelConfig(StyleEncoderConfig(in_dim=100), CanonicalDecoderConfig())
    with pytest.raises(MotionsError):
        StyleModelConfig.from_dict({"encoder": {}})


def test_cpu_config_cost_budget_and_linear_in_frames():
    c60 = sm.measure_cost(CONFIGS["cpu"], 60)
    c240 = sm.measure_cost(CONFIGS["cpu"], 240)
    assert c240["total"] <= 1.0e9                       # DESIGN §6: about 1 GFLOP per window
    assert c240["decoder"] > 5 * c240["encoder"]        # the joint-token stage dominates
    assert c240["decoder"] / c60["decoder"] == pytest.approx(4.0, rel=0.02)


# ----------------------------------------------------------------------------- checkpoints


def test_checkpoint_round_trip(tmp_path):
    model = tiny()
    stats = np.linspace(0, 1, FEAT, dtype=np.float32)
    path = tmp_path / "style.safetensors"
    save_checkpoint(path, model, {"step": 12, "note": "x", "mean": stats})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["style.safetensors"]
    loaded, extra = load_checkpoint(path)
    assert loaded.config == model.config and not loaded.training
    assert extra["step"] == 12 and extra["note"] == "x"
    np.testing.assert_array_equal(extra["mean"], stats)
    x = torch.randn(2, 11, FEAT)
    with torch.no_grad():
        a, b = model(x), loaded(x)
    for u, v in zip(a, b):
        assert torch.equal(u, v)


def test_checkpoint_errors(tmp_path):
    model = tiny()
    with pytest.raises(FormatError):
        load_checkpoint(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(FormatError, match="junk"):
        load_checkpoint(junk)
    with pytest.raises(FormatError):
        save_checkpoint(tmp_path / "bad.safetensors", model, {"f": object()})
    assert not (tmp_path / "bad.safetensors").exists()
    from safetensors.torch import save_file
    other = tmp_path / "other.safetensors"
    save_file({"w": torch.zeros(2)}, str(other), metadata={"format": "something else"})
    with pytest.raises(FormatError, match="format"):
        load_checkpoint(other)


# ----------------------------------------------------------------------------- ONNX


class _EncodeDecode(torch.nn.Module):
    def __init__(self, model: StyleModel):
        super().__init__()
        self.model = model

    def forward(self, x):
        out = self.model(x)
        return out.f_p, out.mu, out.sigma, out.f_omega, out.x_hat


@pytest.mark.slow
def test_encoder_decoder_export_to_onnx_and_match_ort(tmp_path):
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from test_nets import check_onnx_ops

    model = tiny()                                       # window = 1: exercises the masks
    wrapper = _EncodeDecode(model).eval()
    B, T = torch.export.Dim("B", min=1, max=64), torch.export.Dim("T", min=2, max=4096)
    path = tmp_path / "style.onnx"
    torch.onnx.export(wrapper, (torch.randn(2, 9, FEAT),), str(path), dynamo=True,
                      opset_version=18, external_data=False, input_names=["x"],
                      output_names=["f_p", "mu", "sigma", "f_omega", "x_hat"],
                      dynamic_shapes={"x": {0: B, 1: T}}, verbose=False)
    m = onnx.load(str(path))
    onnx.checker.check_model(m, full_check=True)
    check_onnx_ops(m)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for b, t in [(1, 5), (3, 37)]:
        x = torch.randn(b, t, FEAT)
        with torch.no_grad():
            ref = [r.numpy() for r in wrapper(x)]
        outs = sess.run(None, {"x": x.numpy()})
        for r, o in zip(ref, outs):
            assert o.shape == r.shape
            np.testing.assert_allclose(o, r, rtol=1e-3, atol=1e-4)
