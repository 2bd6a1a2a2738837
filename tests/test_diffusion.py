"""Noise schedule and sampler: known answers with an oracle denoiser (DESIGN §7)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from motions_runtime import diffusion as D
from motions_runtime.diffusion import Prediction, Sampler
from motions_runtime.errors import MotionsError

SCHED = D.cosine_schedule(1000)


def _x0(shape=(2, 8, 5), seed=0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-2, 2, shape).astype(np.float32)


# --------------------------------------------------------------------------- schedule
def test_cosine_schedule_properties():
    s = SCHED
    assert s.num_steps == 1000
    for a in (s.betas, s.alphas, s.alphas_cumprod, s.alphas_cumprod_prev, s.posterior_variance):
        assert a.dtype == np.float64 and a.shape == (1000,)
    assert np.all(np.diff(s.alphas_cumprod) < 0)
    assert s.alphas_cumprod[0] > 0.9999 and s.alphas_cumprod[-1] < 1e-6
    assert np.all(s.betas > 0) and np.all(s.betas <= 0.999 + 1e-15)
    assert s.betas[-1] == pytest.approx(0.999)  # clipped at the end, as in the paper
    np.testing.assert_allclose(s.alphas_cumprod_prev[1:], s.alphas_cumprod[:-1])
    assert s.alphas_cumprod_prev[0] == 1.0 and s.alpha_bar(-1) == 1.0
    assert s.posterior_variance[0] == 0.0
    # Nichol & Dhariwal Eq. 17: alpha_bar follows f(t)/f(0) where no clipping happened
    t = np.arange(1, 900)
    f = lambda x: np.cos((x / 1000 + 0.008) / 1.008 * np.pi / 2) ** 2  # noqa: E731
    np.testing.assert_allclose(s.alphas_cumprod[t - 1], f(t) / f(0), rtol=1e-10)
    with pytest.raises(MotionsError):
        s.alpha_bar(1000)
    with pytest.raises(MotionsError):
        D.cosine_schedule(0)


def test_schedule_dict_round_trip_is_json_safe():
    for s in (D.cosine_schedule(250, s=0.01, max_beta=0.99), D.linear_schedule(100)):
        d = json.loads(json.dumps(s.to_dict()))
        r = D.Schedule.from_dict(d)
        assert r.kind == s.kind and r.num_steps == s.num_steps and r.params == s.params
        np.testing.assert_array_equal(r.alphas_cumprod, s.alphas_cumprod)
    with pytest.raises(MotionsError, match="kind"):
        D.Schedule.from_dict({"kind": "sigmoid", "num_steps": 10})
    with pytest.raises(MotionsError, match="parameters"):
        D.Schedule.from_dict({"kind": "cosine", "num_steps": 10, "tau": 1})


def test_linear_schedule():
    s = D.linear_schedule(1000)
    assert s.betas[0] == pytest.approx(1e-4) and s.betas[-1] == pytest.approx(0.02)
    assert np.all(np.diff(s.alphas_cumprod) < 0)


def test_q_sample_statistics():
    rng = np.random.default_rng(1)
    n = 20000
    for t in (0, 100, 500, 999):
        x0 = np.full((n, 3), 1.5, np.float32)
        xt = D.q_sample(SCHED, x0, np.full(n, t), rng.standard_normal((n, 3)).astype(np.float32))
        assert xt.dtype == np.float32 and xt.shape == (n, 3)
        ab = SCHED.alphas_cumprod[t]
        assert xt.mean() == pytest.approx(1.5 * np.sqrt(ab), abs=0.02)
        assert xt.var() == pytest.approx(1 - ab, abs=0.02 + 0.02 * (1 - ab))
    # per-sample timesteps broadcast over the trailing dims
    x0 = np.ones((2, 4, 3))
    xt = D.q_sample(SCHED, x0, np.array([0, 999]), np.zeros_like(x0))
    np.testing.assert_allclose(xt[0], np.sqrt(SCHED.alphas_cumprod[0]))
    np.testing.assert_allclose(xt[1], np.sqrt(SCHED.alphas_cumprod[999]))
    with pytest.raises(MotionsError):
        D.q_sample(SCHED, x0, np.array([0, 1000]), np.zeros_like(x0))
    with pytest.raises(MotionsError):
        D.q_sample(SCHED, x0, np.array([0]), np.zeros_like(x0))


# --------------------------------------------------------------------------- timesteps
@pytest.mark.parametrize("sampler,steps,expect_len", [
    (Sampler.DDPM, None, 1000), (Sampler.DDIM, None, D.DEFAULT_DDIM_STEPS),
    (Sampler.DDIM, 50, 50), (Sampler.DDIM, 1, 1), (Sampler.DDIM, 7, 7), (Sampler.DDPM, 20, 20),
    (Sampler.DDIM, 1000, 1000), (Sampler.DPMPP_2M, None, D.DEFAULT_DPM_STEPS), (Sampler.DPMPP_2M, 15, 15),
])
def test_timestep_pairs(sampler, steps, expect_len):
    pairs = D.timestep_pairs(SCHED, steps, sampler)
    assert len(pairs) == expect_len
    assert pairs[0][0] == 999 and pairs[-1][1] == -1
    ts = [t for t, _ in pairs]
    assert all(a > b for a, b in zip(ts, ts[1:]))
    for (_, tp), (tn, _) in zip(pairs, pairs[1:]):
        assert tp == tn
    if expect_len > 1:
        assert pairs[-1][0] == 0
        gaps = -np.diff(ts)
        assert gaps.max() - gaps.min() <= 1  # evenly spaced


def test_timestep_pairs_rejects_bad_counts():
    for bad in (0, 1001, 2.5, True):
        with pytest.raises(MotionsError):
            D.timestep_pairs(SCHED, bad, Sampler.DDIM)


# --------------------------------------------------------------------------- helpers
def test_posterior_is_the_marginal_bridge():
    # If x_t ~ q(x_t | x0) then x_prev ~ N(mean, var) has the marginal q(x_prev | x0).
    rng = np.random.default_rng(2)
    n, x0v, t, tp = 200000, 0.7, 600, 400
    ab_t, ab_p = SCHED.alpha_bar(t), SCHED.alpha_bar(tp)
    x0 = np.full(n, x0v)
    xt = np.sqrt(ab_t) * x0 + np.sqrt(1 - ab_t) * rng.standard_normal(n)
    mean, var = D.posterior_mean_variance(SCHED, x0, xt, t, tp)
    xp = mean + np.sqrt(var) * rng.standard_normal(n)
    assert xp.mean() == pytest.approx(np.sqrt(ab_p) * x0v, abs=0.01)
    assert xp.var() == pytest.approx(1 - ab_p, rel=0.01)
    # unit respacing equals the stored DDPM posterior variance
    assert D.posterior_mean_variance(SCHED, x0, xt, 10, 9)[1] == pytest.approx(SCHED.posterior_variance[10])
    # eta = 1 DDIM sigma is the posterior standard deviation
    assert D.ddim_sigma(SCHED, t, tp, 1.0) ** 2 == pytest.approx(var)
    m, v = D.posterior_mean_variance(SCHED, x0, xt, 5, -1)
    assert v == 0.0 and np.allclose(m, x0)


def test_eps_x0_conversions_invert():
    x0, eps = _x0(), _x0(seed=1)
    xt = D.q_sample(SCHED, x0.astype(np.float64), np.full(2, 300), eps.astype(np.float64))
    np.testing.assert_allclose(D.eps_from_x0(SCHED, xt, 300, x0), eps, atol=1e-6)
    np.testing.assert_allclose(D.x0_from_eps(SCHED, xt, 300, eps), x0, atol=1e-6)


# --------------------------------------------------------------------------- sampler
class Oracle:
    """A denoiser that knows the answer; records the (x_t, t) it is called with."""

    def __init__(self, x0: np.ndarray, prediction: Prediction = Prediction.X0):
        self.x0 = x0.astype(np.float64)
        self.prediction = prediction
        self.calls: list[tuple[np.ndarray, int]] = []

    def __call__(self, x_t: np.ndarray, t: int) -> np.ndarray:
        assert x_t.dtype == np.float32 and isinstance(t, int)
        self.calls.append((x_t.copy(), t))
        if self.prediction is Prediction.X0:
            return self.x0.astype(np.float32)
        return D.eps_from_x0(SCHED, x_t.astype(np.float64), t, self.x0).astype(np.float32)


@pytest.mark.parametrize("steps", [1, 2, 10, 50, 250])
def test_ddim_oracle_recovers_x0_and_stays_on_the_trajectory(steps):
    x0 = _x0()
    oracle = Oracle(x0)
    noise = np.random.default_rng(3).standard_normal(x0.shape)
    out = D.sample(oracle, SCHED, x0.shape, sampler=Sampler.DDIM, steps=steps, eta=0.0,
                   rng=np.random.default_rng(0), noise=noise)
    assert out.dtype == np.float32 and out.shape == x0.shape
    np.testing.assert_array_equal(out, x0)
    # eta = 0 keeps the implied noise fixed: every x_t the model sees is
    # sqrt(ab_t) x0 + sqrt(1 - ab_t) eps with the eps of x_T (DDIM Eq. 12) -- this checks
    # that each step reads the noise level of the pair it names.
    _assert_steps_see_the_noise_of_x_T(oracle, noise, x0, steps, Sampler.DDIM)


@pytest.mark.parametrize("steps", [3, 40])
def test_ddim_eps_prediction_oracle(steps):
    x0 = _x0()
    out = D.sample(Oracle(x0, Prediction.EPS), SCHED, x0.shape, sampler=Sampler.DDIM, steps=steps,
                   rng=np.random.default_rng(0), prediction=Prediction.EPS)
    np.testing.assert_allclose(out, x0, atol=1e-4)


def test_ddim_eta_one_oracle_returns_x0_and_uses_the_rng():
    x0 = _x0()
    o1, o2 = Oracle(x0), Oracle(x0)
    noise = np.zeros(x0.shape)
    a = D.sample(o1, SCHED, x0.shape, sampler=Sampler.DDIM, steps=10, eta=1.0, rng=np.random.default_rng(0),
                 noise=noise)
    D.sample(o2, SCHED, x0.shape, sampler=Sampler.DDIM, steps=10, eta=0.0, rng=np.random.default_rng(0), noise=noise)
    np.testing.assert_array_equal(a, x0)
    assert not np.allclose(o1.calls[3][0], o2.calls[3][0])  # eta > 0 adds noise on the way


@pytest.mark.parametrize("steps", [None, 30])
def test_ddpm_oracle_recovers_x0_and_keeps_the_marginals(steps):
    # Ancestral sampling with the true x0 walks the posterior bridge: every x_t is
    # distributed as q(x_t | x0), and the last step (variance 0) returns x0.
    n = 4000
    x0 = np.full((n, 2), 0.8, np.float32)
    oracle = Oracle(x0)
    out = D.sample(oracle, SCHED, x0.shape, sampler=Sampler.DDPM, steps=steps, rng=np.random.default_rng(4))
    np.testing.assert_allclose(out, x0, atol=1e-6)
    assert len(oracle.calls) == (1000 if steps is None else steps)
    for x_t, t in oracle.calls[:: max(1, len(oracle.calls) // 6)]:
        ab = SCHED.alpha_bar(t)
        assert x_t.mean() == pytest.approx(0.8 * np.sqrt(ab), abs=0.05)
        assert x_t.std() == pytest.approx(np.sqrt(1 - ab), abs=0.03 + 0.05 * np.sqrt(1 - ab))


@pytest.mark.parametrize("steps", [1, 2, 10, 15, 50])
def test_dpmpp_oracle_recovers_x0_and_stays_on_the_trajectory(steps):
    # With the true x0 every step's implied noise is the eps of x_T, the second-order
    # extrapolation of two equal x0's is that x0, and each x_t the model sees lies on
    # the DDIM trajectory sqrt(ab_t) x0 + sqrt(1 - ab_t) eps.
    x0 = _x0()
    oracle = Oracle(x0)
    noise = np.random.default_rng(3).standard_normal(x0.shape)
    out = D.sample(oracle, SCHED, x0.shape, sampler=Sampler.DPMPP_2M, steps=steps,
                   rng=np.random.default_rng(0), noise=noise)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, x0)
    _assert_steps_see_the_noise_of_x_T(oracle, noise, x0, steps, Sampler.DPMPP_2M)


def test_dpmpp_first_order_step_is_ddim():
    rng = np.random.default_rng(5)
    x_t, x0 = rng.standard_normal((3, 4)), rng.standard_normal((3, 4))
    for t, tp in ((999, 900), (500, 450), (20, 0)):
        ab_p = SCHED.alpha_bar(tp)
        ddim = np.sqrt(ab_p) * x0 + np.sqrt(1 - ab_p) * D.eps_from_x0(SCHED, x_t, t, x0)
        np.testing.assert_allclose(D.dpmpp_2m_step(SCHED, x_t, t, tp, x0, None), ddim, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(D.dpmpp_2m_step(SCHED, x_t, 5, -1, x0, (x_t, 0.3)), x0)
    with pytest.raises(MotionsError):
        D.dpmpp_2m_step(SCHED, x_t, 5, 5, x0, None)


class GaussianPosterior:
    """The exact E[x0 | x_t] for data x0 ~ N(m, s^2) per channel: m + s^2 a (x_t - a m) /
    (a^2 s^2 + 1 - a^2), a = sqrt(ab_t). Its probability-flow ODE keeps
    z = (x_t - a m) / sqrt(a^2 s^2 + 1 - a^2) constant, so from x_T it ends at m + s z_T."""

    def __init__(self, m: float, s: float):
        self.m, self.s = m, s

    def __call__(self, x_t: np.ndarray, t: int) -> np.ndarray:
        ab = SCHED.alpha_bar(t)
        a = np.sqrt(ab)
        x = x_t.astype(np.float64)
        return (self.m + self.s ** 2 * a * (x - a * self.m) / (ab * self.s ** 2 + 1 - ab)).astype(np.float32)

    def exact(self, x_T: np.ndarray) -> np.ndarray:
        ab = SCHED.alpha_bar(999)
        return self.m + self.s * (x_T - np.sqrt(ab) * self.m) / np.sqrt(ab * self.s ** 2 + 1 - ab)


def test_dpmpp_solves_the_ode_better_than_ddim_and_agrees_with_it_in_the_limit():
    # unit-variance data, as the normalised motion features are
    model = GaussianPosterior(m=0.2, s=1.0)
    noise = np.random.default_rng(6).standard_normal((4, 16, 3))
    exact = model.exact(noise)

    def run(sampler, steps):
        return D.sample(model, SCHED, noise.shape, sampler=sampler, steps=steps, rng=np.random.default_rng(0),
                        noise=noise)

    e_dpm = {k: float(np.max(np.abs(run(Sampler.DPMPP_2M, k) - exact))) for k in (15, 20, 50, 200)}
    e_ddim = {k: float(np.max(np.abs(run(Sampler.DDIM, k) - exact))) for k in (15, 20, 50, 1000)}
    for k in (15, 20, 50):
        assert e_dpm[k] < 0.7 * e_ddim[k]                    # second order beats first order
    assert e_dpm[15] > e_dpm[20] > e_dpm[50] > e_dpm[200]    # and converges with steps ...
    assert e_dpm[50] / e_dpm[200] > 8                        # ... at second order (16 ideally)
    assert e_dpm[200] < 2e-3 and e_ddim[1000] < 5e-3         # both reach the ODE's answer
    np.testing.assert_allclose(run(Sampler.DPMPP_2M, 500), run(Sampler.DDIM, 1000), atol=5e-3)  # the limit


def test_sampler_is_deterministic_given_the_rng():
    def denoise(x, t):  # a contracting, non-oracle model
        return (0.5 * x + 0.01 * t / 1000).astype(np.float32)

    shape = (2, 6, 3)
    for sampler, eta in ((Sampler.DDPM, 0.0), (Sampler.DDIM, 0.5), (Sampler.DDIM, 0.0), (Sampler.DPMPP_2M, 0.0)):
        kw = dict(sampler=sampler, steps=12, eta=eta)
        a = D.sample(denoise, SCHED, shape, rng=np.random.default_rng(7), **kw)
        b = D.sample(denoise, SCHED, shape, rng=np.random.default_rng(7), **kw)
        c = D.sample(denoise, SCHED, shape, rng=np.random.default_rng(8), **kw)
        np.testing.assert_array_equal(a, b)
        assert not np.allclose(a, c)
    # the documented draw order: the initial noise is the rng's first standard normal
    noise = np.random.default_rng(9).standard_normal(shape)
    a = D.sample(denoise, SCHED, shape, sampler=Sampler.DDIM, steps=5, rng=np.random.default_rng(9))
    b = D.sample(denoise, SCHED, shape, sampler=Sampler.DDIM, steps=5, rng=np.random.default_rng(123), noise=noise)
    np.testing.assert_array_equal(a, b)


def test_sample_clip_and_progress_and_errors():
    seen = []
    out = D.sample(lambda x, t: np.full(x.shape, 5.0, np.float32), SCHED, (3, 2), sampler=Sampler.DDIM, steps=4,
                   rng=np.random.default_rng(0), clip_x0=1.0, progress=lambda i, n: seen.append((i, n)))
    np.testing.assert_array_equal(out, np.ones((3, 2), np.float32))
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    ok = lambda x, t: x  # noqa: E731
    rng = np.random.default_rng(0)
    with pytest.raises(MotionsError, match="shape"):
        D.sample(lambda x, t: x[:1], SCHED, (3, 2), sampler=Sampler.DDIM, steps=4, rng=rng)
    with pytest.raises(MotionsError, match="noise"):
        D.sample(ok, SCHED, (3, 2), sampler=Sampler.DDIM, steps=4, rng=rng, noise=np.zeros((2, 2)))
    with pytest.raises(MotionsError, match="eta"):
        D.sample(ok, SCHED, (3, 2), sampler=Sampler.DDIM, steps=4, rng=rng, eta=-1)
    with pytest.raises(MotionsError, match="rng"):
        D.sample(ok, SCHED, (3, 2), sampler=Sampler.DDIM, steps=4, rng=np.random.RandomState(0))
    with pytest.raises(ValueError):
        D.sample(ok, SCHED, (3, 2), steps=4, rng=rng, sampler="euler")


# ----------------------------------------------------------------------------- guidance
def test_guided_denoiser_known_answers():
    calls = []

    def denoise_at(x, t, alpha):
        calls.append(alpha.copy())
        return np.where(alpha[:, None, None] > 0, 3.0, 1.0) * np.ones_like(x)   # cond 3, uncond 1

    x = np.zeros((2, 5, 4), np.float32)
    plain = D.guided_denoiser(denoise_at, 1.0, 1.0)(x, 10)
    assert np.allclose(plain, 3.0) and len(calls) == 1 and calls[0].shape == (2,)
    g = D.guided_denoiser(denoise_at, 1.0, 2.5)(x, 10)
    assert np.allclose(g, 1.0 + 2.5 * (3.0 - 1.0))                       # uncond + w (cond - uncond)
    assert calls[-1].tolist() == [0, 0, 1, 1]                            # one call of 2B, uncond first
    zero = D.guided_denoiser(denoise_at, 0.0, 4.0)(x, 10)               # alpha 0: content branch only
    assert np.allclose(zero, 1.0)
    with pytest.raises(MotionsError):
        D.guided_denoiser(denoise_at, 1.0, -1.0)


def _assert_steps_see_the_noise_of_x_T(oracle, noise, x0, steps, sampler):
    """The oracle was called at the sampler's timesteps, in order, and every x_t it saw is
    sqrt(ab_t) x0 + sqrt(1 - ab_t) eps with the eps of x_T (a deterministic sampler keeps
    the implied noise fixed)."""
    pairs = D.timestep_pairs(SCHED, steps, sampler)
    assert [t for _, t in oracle.calls] == [t for t, _ in pairs]
    eps = D.eps_from_x0(SCHED, noise, 999, x0.astype(np.float64))
    for x_t, t in oracle.calls:
        ab = SCHED.alpha_bar(t)
        np.testing.assert_allclose(x_t, np.sqrt(ab) * x0 + np.sqrt(1 - ab) * eps, atol=2e-5)
