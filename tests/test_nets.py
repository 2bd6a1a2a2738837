"""Shared network blocks (training/nets.py): graph convolution (paper Eq. 7), AdaIN,
attention written as matmul + softmax, embeddings."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from motions_runtime.errors import MotionsError  # noqa: E402
from motions_runtime.skeleton import Skeleton  # noqa: E402
from motions_training import nets  # noqa: E402

torch.set_num_threads(1)


def chain(n: int) -> Skeleton:
    parents = np.arange(-1, n - 1)
    offsets = np.tile([0.0, 0.1, 0.0], (n, 1))
    return Skeleton(tuple(f"j{i}" for i in range(n)), parents, offsets)


# ----------------------------------------------------------------------------- graph


def test_normalized_adjacency_of_three_joint_chain():
    # A + I = [[1,1,0],[1,1,1],[0,1,1]], degrees (2, 3, 2).
    expected = np.array([[1 / 2, 1 / math.sqrt(6), 0],
                         [1 / math.sqrt(6), 1 / 3, 1 / math.sqrt(6)],
                         [0, 1 / math.sqrt(6), 1 / 2]], dtype=np.float32)
    a_hat = chain(3).adjacency()
    np.testing.assert_allclose(a_hat, expected, atol=1e-7)
    raw = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    np.testing.assert_allclose(nets.normalized_adjacency(raw), expected, atol=1e-7)
    g = nets.GraphConv(a_hat, 4)
    np.testing.assert_allclose(g.adjacency.numpy(), expected, atol=1e-7)
    assert g.num_nodes == 3


def test_normalized_adjacency_rejects_bad_input():
    with pytest.raises(MotionsError):
        nets.normalized_adjacency(np.zeros((2, 3)))
    with pytest.raises(MotionsError):
        nets.normalized_adjacency(np.array([[0, 1], [0, 0]]))
    with pytest.raises(MotionsError):
        nets.GraphConv(np.zeros(3, dtype=np.float32), 4)


def test_graph_conv_is_a_hat_tau_w():
    torch.manual_seed(0)
    a_hat = chain(4).adjacency()
    g = nets.GraphConv(a_hat, 8)
    tau = torch.randn(4, 8)
    expected = torch.from_numpy(a_hat) @ tau @ g.linear.weight.T + g.linear.bias
    torch.testing.assert_close(g(tau), expected, rtol=1e-5, atol=1e-6)
    # batched over leading dims
    taus = torch.randn(2, 3, 4, 8)
    torch.testing.assert_close(g(taus)[1, 2], g(taus[1, 2]), rtol=1e-5, atol=1e-6)


def test_graph_conv_output_depends_only_on_neighbours():
    torch.manual_seed(0)
    g = nets.GraphConv(chain(5).adjacency(), 8)
    tau = torch.randn(5, 8)
    bumped = tau.clone()
    bumped[4] += 10.0                      # joint 4 neighbours: 3 (and itself)
    d = (g(bumped) - g(tau)).abs().amax(dim=-1)
    assert torch.all(d[:3] == 0.0)
    assert torch.all(d[3:] > 1e-3)


def test_topology_tokens_with_and_without_gcl():
    torch.manual_seed(0)
    a_hat = chain(6).adjacency()
    t = nets.TopologyTokens(a_hat, 16)
    assert t.num_tokens == 6 and t.tokens.shape == (6, 16)
    assert 0.01 < float(t.tokens.detach().std()) < 0.04          # N(0, 0.02) init
    torch.testing.assert_close(t(), t.gcl(t.tokens))
    raw = nets.TopologyTokens(a_hat, 16, use_gcl=False)
    assert raw() is raw.tokens


# ----------------------------------------------------------------------------- AdaIN


def test_adain_sets_per_channel_mean_and_std():
    torch.manual_seed(0)
    x = torch.randn(3, 11, 5, 8) * 4.0 + 2.0
    mu = torch.randn(3, 8)
    sigma = torch.rand(3, 8) + 0.5
    y = nets.adain(x, mu, sigma)
    assert y.shape == x.shape
    torch.testing.assert_close(y.mean(dim=(1, 2)), mu, atol=1e-5, rtol=0)
    torch.testing.assert_close(y.std(dim=(1, 2), unbiased=False), sigma, atol=1e-4, rtol=1e-4)
    # statistics are per sample: changing sample 0 leaves sample 1 alone
    x2 = x.clone()
    x2[0] *= 3.0
    torch.testing.assert_close(nets.adain(x2, mu, sigma)[1], y[1])


def test_adain_padding_mask_ignores_padded_frames():
    torch.manual_seed(0)
    x = torch.randn(2, 9, 4, 6)
    mu, sigma = torch.randn(2, 6), torch.rand(2, 6) + 0.5
    pad = torch.zeros(2, 9, dtype=torch.bool)
    pad[1, 6:] = True
    x_big = x.clone()
    x_big[1, 6:] = 1e3                      # garbage in padded frames
    y = nets.adain(x_big, mu, sigma, padding_mask=pad)
    torch.testing.assert_close(y[1, :6], nets.adain(x[1:, :6], mu[1:], sigma[1:])[0],
                               rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(y[0], nets.adain(x[:1], mu[:1], sigma[:1])[0],
                               rtol=1e-4, atol=1e-5)
    with pytest.raises(MotionsError):
        nets.adain(torch.randn(2, 6), mu, sigma)


# ----------------------------------------------------------------------------- attention


def test_attention_matches_torch_multihead_attention():
    torch.manual_seed(0)
    dim, heads = 16, 4
    ours = nets.MultiHeadAttention(dim, heads).eval()
    ref = torch.nn.MultiheadAttention(dim, heads, batch_first=True).eval()
    with torch.no_grad():
        w = torch.cat([ours.q_proj.weight, ours.k_proj.weight, ours.v_proj.weight])
        b = torch.cat([ours.q_proj.bias, ours.k_proj.bias, ours.v_proj.bias])
        ref.in_proj_weight.copy_(w)
        ref.in_proj_bias.copy_(b)
        ref.out_proj.weight.copy_(ours.out_proj.weight)
        ref.out_proj.bias.copy_(ours.out_proj.bias)
    x, mem = torch.randn(2, 5, dim), torch.randn(2, 7, dim)
    mask = torch.zeros(2, 7, dtype=torch.bool)
    mask[0, 4:] = True
    with torch.no_grad():
        torch.testing.assert_close(ours(x), ref(x, x, x, need_weights=False)[0],
                                   rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(
            ours(x, mem, key_padding_mask=mask),
            ref(x, mem, mem, key_padding_mask=mask, need_weights=False)[0], rtol=1e-5, atol=1e-5)


def test_attention_mask_equals_dropping_keys_and_bias_shifts_weights():
    torch.manual_seed(0)
    att = nets.MultiHeadAttention(8, 2).eval()
    x, mem = torch.randn(1, 3, 8), torch.randn(1, 6, 8)
    mask = torch.tensor([[False, True, False, False, True, True]])
    with torch.no_grad():
        torch.testing.assert_close(att(x, mem, key_padding_mask=mask),
                                   att(x, mem[:, [0, 2, 3]]), rtol=1e-5, atol=1e-6)
        # a very negative additive bias on a key is the same as masking it
        bias = torch.zeros(1, 1, 3, 6)
        bias[..., 1] = -1e4
        only_key1 = torch.tensor([[False, True, False, False, False, False]])
        torch.testing.assert_close(att(x, mem, bias=bias),
                                   att(x, mem, key_padding_mask=only_key1), rtol=1e-5, atol=1e-6)
        assert not torch.allclose(att(x, mem, bias=torch.randn(1, 2, 3, 6)), att(x, mem))
        # all keys masked: finite (uniform attention), never NaN
        assert torch.isfinite(att(x, mem, key_padding_mask=torch.ones(1, 6, dtype=torch.bool))).all()


def test_attention_is_batched_over_leading_dims():
    torch.manual_seed(0)
    att = nets.MultiHeadAttention(8, 2).eval()
    q, kv = torch.randn(2, 4, 5, 8), torch.randn(2, 4, 3, 8)
    with torch.no_grad():
        out = att(q, kv)
        assert out.shape == (2, 4, 5, 8)
        torch.testing.assert_close(out[1, 2], att(q[1, 2], kv[1, 2]), rtol=1e-5, atol=1e-6)
    with pytest.raises(MotionsError):
        nets.MultiHeadAttention(10, 4)


def test_transformer_layers_shapes_and_memory_dependence():
    torch.manual_seed(0)
    enc = nets.TransformerEncoderLayer(16, 4, 32).eval()
    dec = nets.TransformerDecoderLayer(16, 4, 32).eval()
    x, mem = torch.randn(2, 6, 16), torch.randn(2, 3, 16)
    with torch.no_grad():
        assert enc(x).shape == (2, 6, 16)
        y = dec(x, mem)
        assert y.shape == (2, 6, 16)
        mem2 = mem.clone()
        mem2[:, 2] += 5.0
        assert not torch.allclose(dec(x, mem2), y)
        m = torch.tensor([[False, False, True]] * 2)
        torch.testing.assert_close(dec(x, mem2, memory_mask=m), dec(x, mem, memory_mask=m))


# ----------------------------------------------------------------------------- the rest


def test_gelu_is_exact_gelu():
    x = torch.linspace(-6, 6, 101)
    torch.testing.assert_close(nets.gelu(x), torch.nn.functional.gelu(x), rtol=1e-6, atol=1e-6)


def test_sinusoidal_encoding_values():
    pe = nets.SinusoidalPositionalEncoding(8)
    out = pe(torch.tensor([0.0, 1.0, 2.5]))
    assert out.shape == (3, 8)
    torch.testing.assert_close(out[0], torch.tensor([0.0] * 4 + [1.0] * 4))
    torch.testing.assert_close(out[1, 0], torch.tensor(math.sin(1.0)))
    torch.testing.assert_close(out[2, 4], torch.tensor(math.cos(2.5)))
    assert pe(torch.zeros(2, 3)).shape == (2, 3, 8)
    with pytest.raises(MotionsError):
        nets.SinusoidalPositionalEncoding(7)


def test_timestep_embedding_and_adaln():
    torch.manual_seed(0)
    emb = nets.TimestepEmbedding(16)
    e = emb(torch.tensor([0.0, 10.0, 999.0]))
    assert e.shape == (3, 16) and not torch.allclose(e[0], e[1])
    ln = nets.AdaLN(16, 16)
    x = torch.randn(3, 5, 7, 16)
    # zero-initialised modulation: a plain affine-free LayerNorm
    torch.testing.assert_close(ln(x, e), torch.nn.functional.layer_norm(x, (16,), eps=1e-6))
    with torch.no_grad():
        ln.proj.bias[:16] = 2.0               # shift
        ln.proj.bias[16:] = 1.0               # scale → ×2
    y = ln(x, e)
    torch.testing.assert_close(y, torch.nn.functional.layer_norm(x, (16,), eps=1e-6) * 2 + 2)


def test_drop_path():
    torch.manual_seed(0)
    dp = nets.DropPath(0.5)
    x = torch.ones(64, 3, 4)
    assert torch.equal(dp.eval()(x), x)
    y = dp.train()(x)
    per_sample = y.flatten(1)
    assert set(per_sample.amin(1).tolist()) <= {0.0, 2.0}
    assert torch.equal(per_sample.amin(1), per_sample.amax(1))   # whole samples dropped
    assert 0 < int((per_sample[:, 0] == 0).sum()) < 64
    with pytest.raises(MotionsError):
        nets.DropPath(1.0)


# ----------------------------------------------------------------------------- ONNX

# ai.onnx ops the blocks may lower to (DESIGN §8 forbids Loop/If/Scan/Einsum/Scatter*/
# Attention/Gelu/GroupNorm/RMSNorm and any non-default domain).
SAFE_OPS = {
    "Add", "Cast", "Concat", "Constant", "ConstantOfShape", "Cos", "Div", "Equal", "Erf",
    "Expand", "Gather", "Gemm", "Greater", "GreaterOrEqual", "Identity", "LayerNormalization",
    "Less", "LessOrEqual", "MatMul", "Mod", "Mul", "Neg", "Not", "Or", "And", "Pad", "Range",
    "ReduceMean", "ReduceSum", "Reshape", "Shape", "Sigmoid", "Sin", "Slice", "Softmax",
    "Softplus", "Split", "Sqrt", "Squeeze", "Sub", "Tanh", "Transpose", "Unsqueeze", "Where",
    "Max", "Min", "Clip",
}


def check_onnx_ops(model) -> None:
    bad = {(n.domain, n.op_type) for n in model.graph.node
           if n.domain not in ("", "ai.onnx") or n.op_type not in SAFE_OPS}
    assert not bad, f"unexpected ONNX ops: {sorted(bad)}"


class _DiffusionBlocks(torch.nn.Module):
    """The blocks the TSD uses that E + D do not: step embedding, AdaLN, attention bias."""

    def __init__(self):
        super().__init__()
        self.step = nets.TimestepEmbedding(16)
        self.ada = nets.AdaLN(16, 16)
        torch.nn.init.normal_(self.ada.proj.weight, std=0.1)
        self.layer = nets.TransformerEncoderLayer(16, 2, 32)

    def forward(self, x, s, bias):
        return self.layer(self.ada(x, self.step(s)), bias=bias)


def test_diffusion_blocks_export_to_onnx_and_match_ort(tmp_path):
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    torch.manual_seed(0)
    m = _DiffusionBlocks().eval()

    def inputs(b, t):
        return torch.randn(b, t, 16), torch.rand(b) * 999.0, torch.randn(1, 2, t, t)

    B, T = torch.export.Dim("B", min=1, max=64), torch.export.Dim("T", min=2, max=4096)
    path = tmp_path / "blocks.onnx"
    torch.onnx.export(m, inputs(2, 5), str(path), dynamo=True, opset_version=18,
                      external_data=False, input_names=["x", "s", "bias"],
                      dynamic_shapes={"x": {0: B, 1: T}, "s": {0: B}, "bias": {2: T, 3: T}},
                      verbose=False)
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    check_onnx_ops(model)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for b, t in [(1, 3), (3, 19)]:
        x, s, bias = inputs(b, t)
        with torch.no_grad():
            ref = m(x, s, bias).numpy()
        out = sess.run(None, {"x": x.numpy(), "s": s.numpy(), "bias": bias.numpy()})[0]
        np.testing.assert_allclose(out, ref, rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize("lk", [1, 2, 3, 5])
def test_merged_heads_attention_is_the_split_heads_function(lk, monkeypatch):
    """The merged-heads path (few static keys; with the q/out projections folded in when
    2·H·Lk <= C) computes the same attention as the split-heads path, with bias and mask."""
    import motions_training.nets as N

    torch.manual_seed(lk)
    m = N.MultiHeadAttention(32, 4)
    for p in m.parameters():
        torch.nn.init.normal_(p, std=0.3)
    x, mem = torch.randn(2, 3, 7, 32), torch.randn(2, 3, lk, 32)
    mask = torch.zeros(2, 3, lk, dtype=torch.bool)
    mask[..., -1] = lk > 1
    cases = [dict(), dict(key_padding_mask=mask), dict(bias=torch.randn(4, 7, lk)), dict(bias=torch.randn(7, lk))]
    with torch.no_grad():
        for kw in cases:
            monkeypatch.setattr(N, "MERGED_HEADS_MAX_KEYS", 64)
            merged = m(x, mem, **kw)
            monkeypatch.setattr(N, "MERGED_HEADS_MAX_KEYS", 0)
            split = m(x, mem, **kw)
            torch.testing.assert_close(merged, split, rtol=1e-5, atol=1e-5)
