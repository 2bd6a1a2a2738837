"""The per-character TSD model (training/tsd_model.py): shapes on the real sample skeletons,
the character's adjacency in τΦ's GCL, the frozen canonical decoder, the α blend, the
ablations, the temporal stride, the per-step cost and the ONNX export of ``denoise``."""

from __future__ import annotations


import numpy as np
import pytest
import torch

from conftest import shared
from motions_runtime.canonical import N_OMEGA
from motions_runtime.errors import MotionsError
from motions_runtime.skeleton import Skeleton
from motions_training.style_model import CONFIGS, StyleModel
from motions_training.tsd_model import (
    DENOISER_INPUTS,
    DENOISER_OUTPUTS,
    TSD_PRESETS,
    DenoiseGraph,
    TSDConfig,
    DiffusionDecoder,
    TSDModel,
    measure_denoise_cost,
    temporal_downsample,
    temporal_upsample,
    tsd_config,
)

torch.set_num_threads(1)

# the sample characters with 6, 37, 42 and 54 joints (SOURCES.md)
CHARACTERS = {
    6: ("characters", "minetest", "mt_character.glb"),
    37: ("characters", "wuson", "Testwuson.glb"),
    42: ("characters", "panda", "panda-walk4.egg.pz"),
    54: ("characters", "bcn_epileptic", "BCN_Epileptic.glb"),
}


def _skeleton(n: int) -> Skeleton:
    from motions_runtime.formats import load_motion

    sk = load_motion(shared(*CHARACTERS[n])).skeleton
    assert sk.num_joints == n
    return sk


def _random_skeleton(n: int, seed: int = 0, roots: int = 1) -> Skeleton:
    rng = np.random.default_rng(seed)
    parents = [-1] * roots + [int(rng.integers(0, i)) for i in range(roots, n)]
    return Skeleton([f"j{i}" for i in range(n)], np.array(parents), rng.normal(size=(n, 3)))


@pytest.fixture(scope="module")
def style_tiny() -> StyleModel:
    torch.manual_seed(0)
    return StyleModel(CONFIGS["tiny"]).eval()


def _inputs(cfg: TSDConfig, b: int, t: int, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(b, t, cfg.char_dim, generator=g), torch.rand(b, generator=g) * 999.0,
            torch.randn(b, cfg.dim, generator=g), torch.randn(b, cfg.dim, generator=g),
            torch.rand(b, cfg.dim, generator=g) + 0.5)


def _fresh_decoder(style: StyleModel):
    """A private copy of D, so that freezing it in one model does not leak across tests."""
    d = StyleModel(style.config).decoder
    d.load_state_dict(style.decoder.state_dict())
    return d


@pytest.mark.parametrize("n", sorted(CHARACTERS))
def test_shapes_on_the_sample_skeletons(n: int, style_tiny: StyleModel) -> None:
    sk = _skeleton(n)
    torch.manual_seed(n)
    model = TSDModel(tsd_config("tiny", n, joint_stride=2 if n == 37 else 1), sk.adjacency(),
                     _fresh_decoder(style_tiny))
    cfg = model.config
    assert cfg.char_dim == n * 6 + 3
    x, s, f_p, mu, sigma = _inputs(cfg, 2, 19)            # odd length: exercises the stride
    out = model(x, s, f_p, mu, sigma)
    assert out.x0_content.shape == out.x0_styled.shape == (2, 19, n * 6 + 3)
    assert out.f_omega_styled.shape == (2, 19, N_OMEGA, cfg.dim)
    assert torch.isfinite(out.x0_styled).all()
    # the root channels come from the independent conv net: the same in both branches
    torch.testing.assert_close(out.x0_content[..., -3:], out.x0_styled[..., -3:])
    y = model.denoise(x, s, f_p, mu, sigma, torch.full((2,), 0.5))
    assert y.shape == (2, 19, n * 6 + 3)


@pytest.mark.parametrize("self_attention", [False, True])
def test_decoder_queries_once_in_eval_are_the_per_frame_queries_of_training(self_attention: bool,
                                                                            style_tiny: StyleModel) -> None:
    """The diffusion decoder's queries are broadcast in eval and copied per (sample, frame)
    in training (for dropout): without dropout, one function."""
    cfg = tsd_config("tiny", 9, dropout=0.0, dec_self_attention=self_attention)
    dec = DiffusionDecoder(cfg, _random_skeleton(9).adjacency())
    f = torch.randn(2, 7, N_OMEGA, cfg.dim, generator=torch.Generator().manual_seed(1))
    pos = torch.arange(7, dtype=torch.float32)
    with torch.no_grad():
        once, per_frame = dec.eval()(f, pos), dec.train()(f, pos)
    assert once.shape == per_frame.shape == (2, 7, 9 * 6)
    torch.testing.assert_close(once, per_frame, rtol=1e-5, atol=1e-6)


def test_tau_phi_gcl_uses_the_character_adjacency(style_tiny: StyleModel) -> None:
    sk = _skeleton(37)
    model = TSDModel.for_skeleton(sk, style_tiny, "tiny")
    tet = model.tau_phi
    np.testing.assert_array_equal(tet.gcl.adjacency.numpy(), sk.adjacency())
    # Eq. 7: τ' = Â τ W (+ b)
    want = (torch.from_numpy(sk.adjacency()) @ tet.tokens) @ tet.gcl.linear.weight.T + tet.gcl.linear.bias
    torch.testing.assert_close(tet(), want)
    # a skeleton with several roots (the 0 A.D. wolf has some) works the same way
    wolf = _random_skeleton(32, seed=3, roots=3)
    m2 = TSDModel.for_skeleton(wolf, style_tiny, "tiny", use_gcl=False)
    np.testing.assert_array_equal(m2.tau_phi.gcl.adjacency.numpy(), wolf.adjacency())
    torch.testing.assert_close(m2.tau_phi(), m2.tau_phi.tokens)   # no GCL ablation


def test_frozen_canonical_decoder_gets_no_gradient(style_tiny: StyleModel) -> None:
    torch.manual_seed(1)
    model = TSDModel(tsd_config("tiny", 6), _random_skeleton(6).adjacency(), _fresh_decoder(style_tiny))
    model.train()
    assert not model.canonical.training                       # D stays in eval mode
    assert all(not p.requires_grad for p in model.canonical.parameters())
    d_before = {k: v.clone() for k, v in model.canonical.state_dict().items()}
    opt = torch.optim.SGD(model.trainable_parameters(), lr=0.1)
    x, s, f_p, mu, sigma = _inputs(model.config, 2, 12)
    out = model(x, s, f_p, mu, sigma)
    loss = (out.x0_content ** 2).mean() + (out.x0_styled ** 2).mean() + (out.f_omega_styled ** 2).mean()
    loss.backward()
    assert all(p.grad is None for p in model.canonical.parameters())
    trained = {"tau_phi": model.tau_phi.tokens, "qna query": model.encoder.blocks[0].attn.query,
               "qna input": model.encoder.in_proj.weight, "decoder": model.decoder.layers[0].cross_attn.q_proj.weight,
               "heads": model.decoder.heads.weight, "root net": model.root_net.convs[0].weight}
    for name, p in trained.items():
        assert p.grad is not None and p.grad.abs().max() > 0, name
    ids = {id(p) for p in model.trainable_parameters()}
    assert ids.isdisjoint(id(p) for p in model.canonical.parameters())
    opt.step()
    for k, v in model.canonical.state_dict().items():
        assert torch.equal(v, d_before[k]), k


def test_alpha_blends_content_and_stylised_branches(style_tiny: StyleModel) -> None:
    torch.manual_seed(2)
    model = TSDModel(tsd_config("tiny", 37, joint_stride=2), _random_skeleton(37).adjacency(),
                     _fresh_decoder(style_tiny)).eval()
    x, s, f_p, mu, sigma = _inputs(model.config, 2, 21)
    with torch.no_grad():
        out = model(x, s, f_p, mu, sigma)
        a0 = model.denoise(x, s, f_p, mu, sigma, torch.zeros(2))
        a1 = model.denoise(x, s, f_p, mu, sigma, torch.ones(2))
        mixed = model.denoise(x, s, f_p, mu, sigma, torch.tensor([0.0, 1.0]))
        half = model.denoise(x, s, f_p, mu, sigma, torch.full((2,), 0.5))
    torch.testing.assert_close(a0, out.x0_content, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(a1, out.x0_styled, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(mixed[0], out.x0_content[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(mixed[1], out.x0_styled[1], rtol=1e-5, atol=1e-6)
    assert (out.x0_content - out.x0_styled).abs().max() > 1e-3    # the branches differ
    assert (half - a0).abs().max() > 1e-4 and (half - a1).abs().max() > 1e-4


def test_detail_head_starts_at_zero_and_learns(style_tiny: StyleModel) -> None:
    """The full-rate head (``detail_head``, the default preset's) adds nothing at init, so
    a model starts as the joint-token stage alone, and it gets a gradient in both branches."""
    sk = _random_skeleton(9, seed=4)
    torch.manual_seed(6)
    plain = TSDModel(tsd_config("tiny", 9, joint_stride=3), sk.adjacency(), _fresh_decoder(style_tiny)).eval()
    torch.manual_seed(6)
    head = TSDModel(tsd_config("tiny", 9, joint_stride=3, detail_head=True), sk.adjacency(),
                    _fresh_decoder(style_tiny)).eval()
    x, s, f_p, mu, sigma = _inputs(plain.config, 2, 20)
    with torch.no_grad():
        a = plain.denoise(x, s, f_p, mu, sigma, torch.ones(2))
        b = head.denoise(x, s, f_p, mu, sigma, torch.ones(2))
    torch.testing.assert_close(a, b)
    out = head(x, s, f_p, mu, sigma)
    ((out.x0_content[..., :54] - 1.0) ** 2).mean().backward()
    assert head.detail.weight.grad is not None and head.detail.weight.grad.abs().max() > 0
    # the head acts at every frame: a change of it moves frames the stride would interpolate
    with torch.no_grad():
        head.detail.bias[0] = 1.0
        c = head.denoise(x, s, f_p, mu, sigma, torch.ones(2))
    torch.testing.assert_close(c[..., 0] - b[..., 0], torch.ones(2, 20))


def test_the_default_preset_is_the_cheap_layout() -> None:
    cfg = tsd_config("cpu", 37)
    assert (cfg.joint_stride, cfg.dec_layers, cfg.qna.blocks, cfg.detail_head) == (6, 1, 4, True)
    old = tsd_config("cpu-s2", 37)
    assert (old.joint_stride, old.dec_layers, old.qna.blocks, old.detail_head) == (2, 2, 8, False)


def test_ablations(style_tiny: StyleModel) -> None:
    sk = _random_skeleton(9, seed=5)
    torch.manual_seed(3)
    x, s, f_p, mu, sigma = _inputs(tsd_config("tiny", 9), 2, 10)
    f_p2 = torch.randn(f_p.shape, generator=torch.Generator().manual_seed(9))  # (D layer-norms its keys)
    alpha = torch.ones(2)
    base = TSDModel.for_skeleton(sk, style_tiny, "tiny").eval()
    with torch.no_grad():
        # D has an f_p key: the default model listens to f_p ...
        assert (base.denoise(x, s, f_p, mu, sigma, alpha) - base.denoise(x, s, f_p2, mu, sigma, alpha)).abs().max() > 1e-5
        clip = TSDModel.for_skeleton(sk, style_tiny, "tiny", clip_style=True).eval()
        # ... the MotionCLIP-style ablation does not (zeros replace f_p in D's keys)
        torch.testing.assert_close(clip.denoise(x, s, f_p, mu, sigma, alpha), clip.denoise(x, s, f_p2, mu, sigma, alpha))
        flat = TSDModel.for_skeleton(sk, style_tiny, "tiny", use_tet=False).eval()
        assert flat.tau_phi is None
        assert not any("tet" in k for k in flat.decoder.state_dict())
        y = flat.denoise(x, s, f_p, mu, sigma, alpha)
        assert y.shape == (2, 10, 9 * 6 + 3) and torch.isfinite(y).all()
        no_gcl = TSDModel.for_skeleton(sk, style_tiny, "tiny", use_gcl=False).eval()
        assert no_gcl.denoise(x, s, f_p, mu, sigma, alpha).shape == (2, 10, 57)
        xa = TSDModel.for_skeleton(sk, style_tiny, "tiny", dec_self_attention=False, time_code=False).eval()
        assert xa.denoise(x, s, f_p, mu, sigma, alpha).shape == (2, 10, 57)


def test_temporal_stride_resampling() -> None:
    t = torch.arange(11.0).reshape(1, 11, 1) * 0.5 + 2.0          # a linear ramp
    for k in (2, 3):
        c = temporal_downsample(t, k)
        assert c.shape[1] == -(-11 // k)
        # the triangle filter keeps a ramp in the interior and a constant everywhere
        torch.testing.assert_close(c[:, 1:-1, 0], t[:, ::k][:, 1:-1, 0])
        torch.testing.assert_close(temporal_downsample(torch.ones(2, 11, 3), k), torch.ones(2, c.shape[1], 3))
        up = temporal_upsample(t[:, ::k], k, 11)
        assert up.shape == (1, 11, 1)
        last = (c.shape[1] - 1) * k
        torch.testing.assert_close(up[:, :last + 1], t[:, :last + 1])   # exact where it interpolates
        torch.testing.assert_close(up[:, last:], t[:, last:last + 1].expand(1, 11 - last, 1))  # held
    assert temporal_downsample(t, 1) is t and temporal_upsample(t, 1, 11) is t


def test_configs_and_errors(style_tiny: StyleModel) -> None:
    for name in TSD_PRESETS:
        cfg = tsd_config(name, 37)
        assert cfg.dim == CONFIGS[name.split("-")[0]].decoder.dim   # "cpu-s2" on the "cpu" style model
        assert cfg.qna.receptive_field == 1 + cfg.qna.blocks * (cfg.qna.window - 1)   # 17, "cpu": 9
        assert TSDConfig.from_dict(cfg.to_dict()) == cfg
    assert tsd_config("cpu", 5, qna=dict(blocks=4)).qna.blocks == 4
    with pytest.raises(MotionsError):
        tsd_config("huge", 5)
    with pytest.raises(MotionsError):
        TSDConfig.from_dict({**tsd_config("tiny", 5).to_dict(), "bogus": 1})
    with pytest.raises(MotionsError):
        TSDConfig(char_dim=30, num_joints=5, dim=16, qna=tsd_config("tiny", 5).qna)
    with pytest.raises(MotionsError):                             # C differs from D's
        TSDModel(tsd_config("cpu", 5), _random_skeleton(5).adjacency(), style_tiny.decoder)
    with pytest.raises(MotionsError):                             # adjacency of another skeleton
        TSDModel(tsd_config("tiny", 5), _random_skeleton(6).adjacency(), style_tiny.decoder)
    m = TSDModel.for_skeleton(_random_skeleton(5), style_tiny, "tiny")
    x, s, f_p, mu, sigma = _inputs(m.config, 1, 8)
    with pytest.raises(MotionsError):
        m.denoise(x[..., :-1], s, f_p, mu, sigma, torch.ones(1))


def test_cpu_preset_step_cost() -> None:
    """One step of a 240-frame, 37-joint clip: 0.31 GFLOP with the default preset (the
    SinMDM-sized reference of benchmarks/bench_vs_sinmdm.py does about 0.66), 1.04 with
    the earlier "cpu-s2" (DESIGN §6's ≈ 1 GFLOP sizing); linear in frames."""
    torch.manual_seed(4)
    style = StyleModel(CONFIGS["cpu"]).eval()
    model = TSDModel.for_skeleton(_random_skeleton(37), style, "cpu")
    c240 = measure_denoise_cost(model, 240, repeats=1)
    c480 = measure_denoise_cost(model, 480, repeats=1)
    assert 0.25e9 < c240["flops"] < 0.4e9
    assert c480["flops"] == pytest.approx(2 * c240["flops"], rel=0.02)
    old = measure_denoise_cost(TSDModel.for_skeleton(_random_skeleton(37), style, "cpu-s2"), 240, repeats=1)
    assert 0.8e9 < old["flops"] < 1.25e9


@pytest.mark.slow
def test_denoise_exports_to_onnx_and_matches_ort(tmp_path, style_tiny: StyleModel) -> None:
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    torch.manual_seed(5)
    # two QnA blocks instead of eight: the same graph pieces, a third less export time; the
    # default preset's full-rate detail head, with weights that are not zero
    model = TSDModel(tsd_config("tiny", 6, joint_stride=2, qna=dict(blocks=2), detail_head=True),
                     _skeleton(6).adjacency(), _fresh_decoder(style_tiny)).eval()
    with torch.no_grad():
        model.detail.weight.normal_(0.0, 0.1)
    graph = DenoiseGraph(model).eval()
    cfg = model.config
    batch = torch.export.Dim("batch", min=1, max=1024)
    frames = torch.export.Dim("frames", min=4, max=100000)
    dyn = {"x_s": {0: batch, 1: frames}, **{k: {0: batch} for k in DENOISER_INPUTS[1:]}}
    example = _inputs(cfg, 2, 40) + (torch.rand(2),)
    path = tmp_path / "denoiser.onnx"
    torch.onnx.export(graph, example, str(path), dynamo=True, opset_version=18, external_data=False,
                      input_names=list(DENOISER_INPUTS), output_names=list(DENOISER_OUTPUTS),
                      dynamic_shapes=dyn, optimize=False, verbose=False)
    proto = onnx.load(str(path))
    onnx.checker.check_model(proto, full_check=True)
    ops = {n.op_type for n in proto.graph.node}
    assert not ops & {"Loop", "If", "Scan", "Einsum", "ScatterND", "ScatterElements", "Gelu"}
    assert all(n.domain in ("", "ai.onnx") for n in proto.graph.node)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == list(DENOISER_INPUTS)
    for b, t in ((1, 4), (1, 33), (3, 96)):     # 4 frames: 2 coarse frames at stride 2
        inp = _inputs(cfg, b, t, seed=t) + (torch.rand(b),)
        with torch.no_grad():
            want = model.denoise(*inp).numpy()
        got = sess.run(None, {k: v.numpy() for k, v in zip(DENOISER_INPUTS, inp)})[0]
        assert got.shape == (b, t, cfg.char_dim)
        np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)
