"""Diffusion noise schedule and the one sampler (DESIGN §7), numpy only.

The schedule is plain data built by one pure function (:func:`cosine_schedule`); the
sampler (:func:`sample`) is a pure function of a denoise callable, the schedule, the
step count, the initial noise and a ``numpy.random.Generator``. Torch (training) and ONNX
Runtime (runtime) share it through tiny adapters that turn ``denoise(x_t, t)`` into a call
of their network.

Notation (Ho et al. 2020, "DDPM"; Song et al. 2021, "DDIM"):

- ``t`` is an integer timestep in ``[0, T)``; ``t = -1`` means "clean data", with
  ``alpha_bar(-1) = 1``.
- ``alpha_bar(t) = prod_{s <= t} (1 - beta_s)`` (``Schedule.alphas_cumprod``).
- Forward process: ``x_t = sqrt(alpha_bar_t) x0 + sqrt(1 - alpha_bar_t) eps`` (DDPM Eq. 4).

DPM-Solver++(2M) (Lu et al. 2022, "DPM-Solver++", Algorithm 2, data prediction) is the
second-order multistep solver of the probability-flow ODE in log-SNR time
``lambda_t = log(alpha_t / sigma_t)`` with ``alpha_t = sqrt(alpha_bar_t)``,
``sigma_t = sqrt(1 - alpha_bar_t)`` (:func:`dpmpp_2m_step`). It needs only ``denoise(x_t, t)``
once per step, like DDIM, so guidance that wraps the callable works unchanged.

Sampling walks explicit ``(t, t_prev)`` pairs (:func:`timestep_pairs`); a respaced chain
(e.g. 50 of 1000 steps) uses ``alpha_bar(t)`` and ``alpha_bar(t_prev)`` of the original
schedule, i.e. the respaced step's beta is ``1 - alpha_bar(t) / alpha_bar(t_prev)``
(Nichol & Dhariwal 2021, §4). The pairs are never recomputed inside a step, so the noise
level a step reads is the one the pair names.
"""

from __future__ import annotations

import enum
import logging
import os
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from motions_runtime.errors import FormatError, MotionsError

log = logging.getLogger(__name__)

#: Steps of a DDIM chain when ``steps`` is None (DESIGN §7: 20-100 steps).
DEFAULT_DDIM_STEPS = 50
#: Steps of a DPM-Solver++(2M) chain when ``steps`` is None (docs/performance.md: the
#: smallest count whose motion figures stay within noise of 50-step DDIM).
DEFAULT_DPM_STEPS = 10

#: The sampler and chain length a newly exported bundle names in its manifest's
#: ``sampler_defaults`` (:class:`SamplerDefaults`): DPM-Solver++(2M) at the smallest step
#: count whose motion-probe figures stayed within noise of 50-step DDIM on the Wuson
#: bundle (benchmarks/bench_sampler_steps.py, docs/performance.md).
DEFAULT_SAMPLER = "dpmpp_2m"
DEFAULT_SAMPLER_STEPS = DEFAULT_DPM_STEPS
#: DDIM's stochasticity eta in the defaults (0: deterministic; DPM-Solver++ ignores it).
DEFAULT_ETA = 0.0
#: The branch blend alpha in the defaults: 1 = the stylize branch only (0 = content).
DEFAULT_ALPHA = 1.0
#: The classifier-free guidance scale in the defaults: 1 = no guidance (one plain call).
DEFAULT_GUIDANCE = 1.0
#: The largest guidance scale a manifest or a caller may name.
MAX_GUIDANCE = 10.0
#: T, the length of the noise schedule every model is trained with (DESIGN §7).
DEFAULT_SCHEDULE_STEPS = 1000

#: Legacy: the ``sampler_defaults`` keys a bundle's manifest may lack, with the value each
#: takes. Bundles exported before classifier-free guidance (commit 51a483b, 2026-12-17)
#: name no ``guidance``; they sample without it.
LEGACY_SAMPLER_DEFAULTS: dict[str, float] = {"guidance": DEFAULT_GUIDANCE}


class Prediction(enum.Enum):
    """What the network predicts: the clean sample (as SinMDM and this project) or the noise."""

    X0 = "x0"
    EPS = "eps"


class Sampler(enum.Enum):
    """DDPM ancestral sampling (posterior q(x_{t-1} | x_t, x0)), DDIM (Song et al. 2021) or
    DPM-Solver++(2M) (Lu et al. 2022, deterministic, second-order multistep)."""

    DDPM = "ddpm"
    DDIM = "ddim"
    DPMPP_2M = "dpmpp_2m"


@dataclass(frozen=True)
class SamplerDefaults:
    """The one home of the sampling settings a bundle's manifest names
    (``sampler_defaults``, read back as ``Manifest.sampler_defaults``): the runtime takes
    each setting a caller leaves as None from there. ``sampler`` is a :class:`Sampler`
    value, ``steps`` the chain length, ``eta`` DDIM's stochasticity (>= 0), ``alpha`` the
    branch blend in [0, 1], ``guidance`` the classifier-free guidance scale in [0, 10]
    (1 = none). ``SamplerDefaults()`` is what a newly exported bundle names."""

    sampler: str = DEFAULT_SAMPLER
    steps: int = DEFAULT_SAMPLER_STEPS
    eta: float = DEFAULT_ETA
    alpha: float = DEFAULT_ALPHA
    guidance: float = DEFAULT_GUIDANCE

    def __post_init__(self) -> None:
        Sampler(self.sampler)  # a ValueError names a sampler that does not exist

    def chain_steps(self, sampler: Sampler | str, total: int) -> int:
        """The chain length of a caller who names no ``steps``: every step of the
        schedule (``total``) for DDPM, else :attr:`steps` (at most ``total``)."""
        return total if Sampler(sampler) is Sampler.DDPM else min(self.steps, total)

    def to_dict(self) -> dict:
        return {"sampler": self.sampler, "steps": self.steps, "eta": self.eta, "alpha": self.alpha,
                "guidance": self.guidance}

    @classmethod
    def from_dict(cls, d: object, path: str | os.PathLike | None = None, *, max_steps: int | None = None,
                  field_name: str = "sampler_defaults") -> "SamplerDefaults":
        """Read a manifest's ``sampler_defaults`` object strictly: every field of
        :meth:`to_dict` must be present (only :data:`LEGACY_SAMPLER_DEFAULTS` may be
        missing) with its type and range (``steps`` at most ``max_steps``, the schedule's
        length, when given); keys this runtime does not read are ignored, as
        everywhere in a manifest. Raises :class:`~motions_runtime.errors.FormatError`
        naming ``path`` (the manifest) and the field, e.g.
        ``.../manifest.json: sampler_defaults.steps must be an integer in 1..1000, got 'ten'``."""
        if not isinstance(d, dict):
            raise FormatError(path, f"{field_name} must be a JSON object, got {type(d).__name__}")

        def value(key: str):
            if key in d:
                return d[key]
            if key in LEGACY_SAMPLER_DEFAULTS:
                return LEGACY_SAMPLER_DEFAULTS[key]
            raise FormatError(path, f"{field_name}: missing key {key!r}")

        def need(ok: bool, key: str, want: str, v) -> None:
            if not ok:
                raise FormatError(path, f"{field_name}.{key} must be {want}, got {repr(v)[:60]}")

        def num(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))

        samplers = tuple(s.value for s in Sampler)
        sampler, steps, eta, alpha, guidance = (value(k) for k in ("sampler", "steps", "eta", "alpha", "guidance"))
        need(sampler in samplers, "sampler", f"one of {samplers}", sampler)
        hi = f" in 1..{max_steps}" if max_steps is not None else " >= 1"
        need(isinstance(steps, int) and not isinstance(steps, bool) and 1 <= steps <= (max_steps or steps), "steps",
             f"an integer{hi}", steps)
        need(num(eta) and eta >= 0, "eta", "a number >= 0", eta)
        need(num(alpha) and 0 <= alpha <= 1, "alpha", "a number in 0..1", alpha)
        need(num(guidance) and 0 <= guidance <= MAX_GUIDANCE, "guidance", f"a number in 0..{MAX_GUIDANCE:g}",
             guidance)
        return cls(sampler, int(steps), float(eta), float(alpha), float(guidance))


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Schedule:
    """A discrete noise schedule with its derived arrays, all float64 of shape (T,).

    Build one with :func:`cosine_schedule` (or :func:`linear_schedule`); rebuild one from a
    manifest with :meth:`from_dict`. ``kind`` and ``params`` are what the manifest stores
    (the arrays are recomputed from them, never serialised).

    Attributes:
        kind: ``"cosine"`` or ``"linear"``.
        params: the builder's keyword arguments other than ``num_steps``.
        betas: beta_t, (T,).
        num_steps: T.
        alphas: 1 - beta_t.
        alphas_cumprod: alpha_bar_t, strictly decreasing.
        alphas_cumprod_prev: alpha_bar_{t-1}, with alpha_bar_{-1} = 1.
        sqrt_alphas_cumprod, sqrt_one_minus_alphas_cumprod: for :func:`q_sample`.
        posterior_variance: variance of q(x_{t-1} | x_t, x0) (DDPM Eq. 7), 0 at t = 0.
    """

    kind: str
    params: dict
    betas: np.ndarray
    num_steps: int = field(init=False)
    alphas: np.ndarray = field(init=False, repr=False)
    alphas_cumprod: np.ndarray = field(init=False, repr=False)
    alphas_cumprod_prev: np.ndarray = field(init=False, repr=False)
    sqrt_alphas_cumprod: np.ndarray = field(init=False, repr=False)
    sqrt_one_minus_alphas_cumprod: np.ndarray = field(init=False, repr=False)
    posterior_variance: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b = np.asarray(self.betas, dtype=np.float64)
        if b.ndim != 1 or b.size < 1:
            raise MotionsError(f"schedule betas must be a non-empty 1-D array, got shape {b.shape}")
        if not np.all(np.isfinite(b)) or np.any(b <= 0) or np.any(b >= 1):
            raise MotionsError("schedule betas must lie in (0, 1)")
        alphas = 1.0 - b
        ac = np.cumprod(alphas)
        acp = np.concatenate([[1.0], ac[:-1]])
        s = object.__setattr__
        s(self, "params", dict(self.params))
        s(self, "betas", _frozen(b))
        s(self, "num_steps", int(b.size))
        s(self, "alphas", _frozen(alphas))
        s(self, "alphas_cumprod", _frozen(ac))
        s(self, "alphas_cumprod_prev", _frozen(acp))
        s(self, "sqrt_alphas_cumprod", _frozen(np.sqrt(ac)))
        s(self, "sqrt_one_minus_alphas_cumprod", _frozen(np.sqrt(1.0 - ac)))
        s(self, "posterior_variance", _frozen(b * (1.0 - acp) / (1.0 - ac)))

    def alpha_bar(self, t: int) -> float:
        """alpha_bar at timestep ``t`` in [-1, T); ``alpha_bar(-1) = 1`` (clean data)."""
        t = int(t)
        if not -1 <= t < self.num_steps:
            raise MotionsError(f"timestep {t} outside [-1, {self.num_steps})")
        return 1.0 if t < 0 else float(self.alphas_cumprod[t])

    def to_dict(self) -> dict:
        """JSON-safe description for the manifest: kind, num_steps and the parameters."""
        return {"kind": self.kind, "num_steps": self.num_steps, **self.params}

    @classmethod
    def from_dict(cls, d: dict) -> "Schedule":
        """Rebuild a schedule written by :meth:`to_dict` (the arrays are recomputed)."""
        d = dict(d)
        kind = d.pop("kind", None)
        builders = {"cosine": cosine_schedule, "linear": linear_schedule}
        if kind not in builders:
            raise MotionsError(f"schedule kind must be one of {sorted(builders)}, got {kind!r}")
        try:
            return builders[kind](**d)
        except TypeError as e:
            raise MotionsError(f"bad parameters for a {kind} schedule {d}: {e}") from None


def cosine_schedule(num_steps: int = DEFAULT_SCHEDULE_STEPS, s: float = 0.008, max_beta: float = 0.999) -> Schedule:
    """The cosine schedule of Nichol & Dhariwal 2021 (Eq. 17).

    ``f(t) = cos(((t / T + s) / (1 + s)) * pi / 2) ** 2`` and
    ``beta_t = min(1 - f(t + 1) / f(t), max_beta)`` for t = 0 .. T-1.
    """
    num_steps = int(num_steps)
    if num_steps < 1:
        raise MotionsError(f"num_steps must be >= 1, got {num_steps}")
    if not (s >= 0 and 0 < max_beta < 1):
        raise MotionsError(f"cosine schedule needs s >= 0 and 0 < max_beta < 1, got s={s}, max_beta={max_beta}")
    x = np.arange(num_steps + 1, dtype=np.float64) / num_steps
    f = np.cos((x + s) / (1.0 + s) * np.pi / 2.0) ** 2
    betas = np.minimum(1.0 - f[1:] / f[:-1], max_beta)
    betas = np.maximum(betas, 1e-12)  # s = 0 gives beta_0 = 0 exactly
    return Schedule("cosine", {"s": float(s), "max_beta": float(max_beta)}, betas)


def linear_schedule(num_steps: int = DEFAULT_SCHEDULE_STEPS, beta_start: float = 1e-4,
                    beta_end: float = 0.02) -> Schedule:
    """The linear schedule of Ho et al. 2020 (betas from ``beta_start`` to ``beta_end``),
    scaled by 1000 / T so that any T covers the same noise range."""
    num_steps = int(num_steps)
    if num_steps < 1:
        raise MotionsError(f"num_steps must be >= 1, got {num_steps}")
    k = 1000.0 / num_steps
    lo, hi = k * beta_start, k * beta_end
    if not (0 < lo <= hi < 1):
        raise MotionsError(f"linear schedule betas must lie in (0, 1), got {lo}..{hi}")
    betas = np.linspace(lo, hi, num_steps, dtype=np.float64)
    return Schedule("linear", {"beta_start": float(beta_start), "beta_end": float(beta_end)}, betas)


# --------------------------------------------------------------------------- pure helpers
def _expand(v: np.ndarray, ndim: int) -> np.ndarray:
    """(B,) -> (B, 1, ..., 1) with ``ndim`` dims in total."""
    return v.reshape(v.shape + (1,) * (ndim - v.ndim))


def q_sample(schedule: Schedule, x0: np.ndarray, t: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Noise clean samples to timesteps ``t`` (DDPM Eq. 4).

    Args:
        x0: (B, ...) clean samples.
        t: (B,) integer timesteps in [0, T).
        noise: standard normal noise, same shape as ``x0``.

    Returns:
        x_t = sqrt(alpha_bar_t) x0 + sqrt(1 - alpha_bar_t) noise, shape of ``x0``, in
        ``x0``'s dtype when it is float32, else float64.
    """
    x0 = np.asarray(x0)
    noise = np.asarray(noise)
    t = np.asarray(t)
    if noise.shape != x0.shape:
        raise MotionsError(f"noise must have the shape of x0 {x0.shape}, got {noise.shape}")
    if x0.ndim < 1 or t.shape != (x0.shape[0],) or not np.issubdtype(t.dtype, np.integer):
        raise MotionsError(f"t must be ({x0.shape[0] if x0.ndim else '?'},) integers, got {t.shape} {t.dtype}")
    if np.any(t < 0) or np.any(t >= schedule.num_steps):
        raise MotionsError(f"timesteps must lie in [0, {schedule.num_steps}), got {t.min()}..{t.max()}")
    a = _expand(schedule.sqrt_alphas_cumprod[t], x0.ndim)
    b = _expand(schedule.sqrt_one_minus_alphas_cumprod[t], x0.ndim)
    out = a * x0 + b * noise
    return out.astype(np.float32) if x0.dtype == np.float32 else out


def eps_from_x0(schedule: Schedule, x_t: np.ndarray, t: int, x0: np.ndarray) -> np.ndarray:
    """The noise implied by a clean-sample estimate: (x_t - sqrt(ab_t) x0) / sqrt(1 - ab_t)."""
    ab = schedule.alpha_bar(t)
    return (x_t - np.sqrt(ab) * x0) / np.sqrt(1.0 - ab)


def x0_from_eps(schedule: Schedule, x_t: np.ndarray, t: int, eps: np.ndarray) -> np.ndarray:
    """The clean sample implied by a noise estimate: (x_t - sqrt(1 - ab_t) eps) / sqrt(ab_t)."""
    ab = schedule.alpha_bar(t)
    return (x_t - np.sqrt(1.0 - ab) * eps) / np.sqrt(ab)


def posterior_mean_variance(
    schedule: Schedule, x0: np.ndarray, x_t: np.ndarray, t: int, t_prev: int
) -> tuple[np.ndarray, float]:
    """Mean and variance of q(x_{t_prev} | x_t, x0) (DDPM Eq. 6-7) for a possibly respaced
    step ``t -> t_prev`` (t_prev < t, -1 = clean), whose beta is 1 - ab_t / ab_{t_prev}.

    Returns:
        mean (shape of x_t), variance (a float; 0 when t_prev = -1).
    """
    t, t_prev = int(t), int(t_prev)
    if not t_prev < t:
        raise MotionsError(f"t_prev ({t_prev}) must be smaller than t ({t})")
    ab_t, ab_p = schedule.alpha_bar(t), schedule.alpha_bar(t_prev)
    alpha = ab_t / ab_p
    beta = 1.0 - alpha
    c0 = np.sqrt(ab_p) * beta / (1.0 - ab_t)
    ct = np.sqrt(alpha) * (1.0 - ab_p) / (1.0 - ab_t)
    var = beta * (1.0 - ab_p) / (1.0 - ab_t)
    return c0 * x0 + ct * x_t, float(var)


def ddim_sigma(schedule: Schedule, t: int, t_prev: int, eta: float) -> float:
    """DDIM's sigma for the step t -> t_prev (Song et al. 2021, Eq. 16); eta = 1 gives the
    DDPM posterior standard deviation, eta = 0 the deterministic sampler."""
    ab_t, ab_p = schedule.alpha_bar(t), schedule.alpha_bar(t_prev)
    return float(eta * np.sqrt((1.0 - ab_p) / (1.0 - ab_t)) * np.sqrt(1.0 - ab_t / ab_p))


def timestep_pairs(schedule: Schedule, num_steps: int | None, sampler: Sampler,
                   start: int | None = None) -> list[tuple[int, int]]:
    """The explicit ``(t, t_prev)`` pairs a sampler walks, first to last.

    The timesteps are ``round(linspace(start, 0, num_steps))`` with ``start`` = T - 1 (pure
    noise level) unless given (a chain from a partly noised clip, :func:`sample`'s ``init``;
    at most ``start + 1`` steps then): they end at 0, are strictly decreasing and evenly
    spaced; each pair's ``t_prev`` is the next pair's ``t``, and the last pair's ``t_prev``
    is -1 (clean).

    Args:
        num_steps: chain length, 1..T. None: every step (T) for DDPM,
            ``min(DEFAULT_DDIM_STEPS, T)`` for DDIM, ``min(DEFAULT_DPM_STEPS, T)`` for
            DPM-Solver++(2M).
        sampler: which sampler the chain is for (only the default length depends on it).
    """
    sampler = Sampler(sampler)
    total = schedule.num_steps
    if num_steps is None:
        num_steps = {Sampler.DDPM: total, Sampler.DDIM: min(DEFAULT_DDIM_STEPS, total),
                     Sampler.DPMPP_2M: min(DEFAULT_DPM_STEPS, total)}[sampler]
    if isinstance(num_steps, bool) or not isinstance(num_steps, (int, np.integer)):
        raise MotionsError(f"steps must be an integer or None, got {num_steps!r}")
    num_steps = int(num_steps)
    if not 1 <= num_steps <= total:
        raise MotionsError(f"steps must lie in [1, {total}], got {num_steps}")
    first = total - 1 if start is None else int(start)
    if not 0 <= first <= total - 1:
        raise MotionsError(f"the chain's first timestep must lie in [0, {total - 1}], got {first}")
    num_steps = min(num_steps, first + 1)
    ts = np.round(np.linspace(first, 0, num_steps)).astype(np.int64)
    assert np.all(np.diff(ts) < 0), ts  # spacing >= 1 keeps rounded steps distinct
    prev = np.concatenate([ts[1:], [-1]])
    return [(int(a), int(b)) for a, b in zip(ts, prev)]


def dpmpp_2m_step(schedule: Schedule, x_t: np.ndarray, t: int, t_prev: int, x0: np.ndarray,
                  prev: tuple[np.ndarray, float] | None) -> np.ndarray:
    """One DPM-Solver++(2M) step ``t -> t_prev`` (Lu et al. 2022, Algorithm 2).

    With ``alpha = sqrt(alpha_bar)``, ``sigma = sqrt(1 - alpha_bar)``,
    ``lambda = log(alpha / sigma)`` and ``h = lambda(t_prev) - lambda(t)``::

        D = x0                                            first order (prev None)
        D = (1 + 1/(2r)) x0 - 1/(2r) x0_last,  r = h_last / h      second order
        x_{t_prev} = (sigma_prev / sigma_t) x_t - alpha_prev (exp(-h) - 1) D

    The first-order step is exactly DDIM (eta = 0). ``t_prev = -1`` (clean data: sigma = 0,
    lambda = inf) returns ``x0``: the final step is first order, as in DPM-Solver++'s
    "lower order final" (and DDIM's last step).

    Args:
        x_t: (B, ...) the current state, float64.
        x0: the model's clean-sample estimate at ``t``, shape of ``x_t``.
        prev: (x0 of the previous step, that step's h) or None for a first-order step.

    Returns:
        x_{t_prev}, shape of ``x_t``.
    """
    t, t_prev = int(t), int(t_prev)
    if not t_prev < t:
        raise MotionsError(f"t_prev ({t_prev}) must be smaller than t ({t})")
    if t_prev < 0:
        return x0
    ab_t, ab_p = schedule.alpha_bar(t), schedule.alpha_bar(t_prev)
    a_p, s_t, s_p = np.sqrt(ab_p), np.sqrt(1.0 - ab_t), np.sqrt(1.0 - ab_p)
    h = dpm_lambda(schedule, t_prev) - dpm_lambda(schedule, t)
    d = x0
    if prev is not None:
        x0_last, h_last = prev
        r = h_last / h
        d = (1.0 + 0.5 / r) * x0 - (0.5 / r) * x0_last
    return (s_p / s_t) * x_t - a_p * np.expm1(-h) * d


def dpm_lambda(schedule: Schedule, t: int) -> float:
    """Half log-SNR ``lambda_t = log(sqrt(alpha_bar_t) / sqrt(1 - alpha_bar_t))`` at a
    timestep t in [0, T) (DPM-Solver's time variable)."""
    ab = schedule.alpha_bar(t)
    if t < 0:
        raise MotionsError("lambda is infinite at t = -1 (clean data)")
    return float(0.5 * (np.log(ab) - np.log1p(-ab)))


# --------------------------------------------------------------------------- the sampler
def sample(
    denoise: Callable[[np.ndarray, int], np.ndarray],
    schedule: Schedule,
    shape: tuple[int, ...],
    *,
    sampler: Sampler,
    steps: int | None = None,
    eta: float = 0.0,
    rng: np.random.Generator,
    noise: np.ndarray | None = None,
    prediction: Prediction = Prediction.X0,
    clip_x0: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    guide: Callable[[np.ndarray, int], np.ndarray] | None = None,
    init: np.ndarray | None = None,
    strength: float = 1.0,
) -> np.ndarray:
    """Draw samples by iterating the reverse process over :func:`timestep_pairs`.

    With ``init`` (clean samples of ``shape``, e.g. the matching engine's clips as features),
    the chain starts from ``init`` noised to t0 = round(strength · (T − 1)) (SDEdit, Meng et
    al. 2022): x_t0 = sqrt(ab_t0) · init + sqrt(1 − ab_t0) · noise, then ``steps`` steps from
    t0 to 0. The clip keeps the init's coarse structure (its rhythm) and the model redraws the
    rest; ``strength`` 1 starts from (almost) pure noise.

    Each step calls ``denoise(x_t, t)`` with ``x_t`` float32 of ``shape`` and ``t`` the
    integer timestep of the original schedule; it returns the network's prediction
    (x0 for ``Prediction.X0``, the noise for ``Prediction.EPS``) of ``shape``. The chain
    state is kept in float64 between calls.

    - DDPM: x_{t_prev} ~ N(posterior mean(x0_hat, x_t), posterior variance) for the
      (respaced) step (DDPM Eq. 6-7); ``eta`` is ignored.
    - DDIM: x_{t_prev} = sqrt(ab_prev) x0_hat + sqrt(1 - ab_prev - sigma^2) eps_hat
      + sigma z, sigma from :func:`ddim_sigma` (Song et al. 2021, Eq. 12).
    - DPM-Solver++(2M): :func:`dpmpp_2m_step`, first order on the first step, second
      order (with the previous step's x0_hat) after it; deterministic, ``eta`` is ignored.

    The last step (t_prev = -1) returns x0_hat without noise.

    Random numbers, in this order, all from ``rng``: the initial x_T =
    ``rng.standard_normal(shape)`` unless ``noise`` is given; then one
    ``rng.standard_normal(shape)`` per step except the last, for DDPM and for DDIM with
    eta > 0 (none for DDIM with eta = 0 nor for DPM-Solver++). The same ``rng`` state and inputs give the same
    output.

    Args:
        denoise: the model adapter ``(x_t float32, t int) -> prediction``.
        schedule: the noise schedule.
        shape: sample shape, e.g. (B, F, dim).
        sampler: ``Sampler.DDPM``, ``Sampler.DDIM`` or ``Sampler.DPMPP_2M`` (no default: a
            bundle names its own in ``sampler_defaults``, see :class:`SamplerDefaults`).
        steps: chain length (see :func:`timestep_pairs`).
        eta: DDIM stochasticity, >= 0 (DDPM and DPM-Solver++ ignore it).
        rng: the only source of randomness.
        noise: the initial x_T (float, ``shape``), or None to draw it from ``rng``.
        prediction: what ``denoise`` returns.
        clip_x0: clip x0_hat to [-clip_x0, clip_x0] before it is used (eps_hat is then
            recomputed from the clipped x0_hat), or None.
        progress: called as ``progress(done, total)`` after every step.
        guide: called as ``guide(x_prev, t_prev)`` after every step but the last, returning
            the state to continue from (float, ``shape``): a conditioning hook such as
            ILVR's low-pass replacement (SinMDM's harmonisation, ``motions_training.sinmdm``).
            It draws its own random numbers; ``rng``'s order above is unchanged.

    Returns:
        float32 array of ``shape``.
    """
    sampler = Sampler(sampler)
    prediction = Prediction(prediction)
    shape = tuple(int(s) for s in shape)
    if not (np.isfinite(eta) and eta >= 0):
        raise MotionsError(f"eta must be >= 0, got {eta}")
    if clip_x0 is not None and not clip_x0 > 0:
        raise MotionsError(f"clip_x0 must be positive or None, got {clip_x0}")
    if not isinstance(rng, np.random.Generator):
        raise MotionsError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    t0 = None
    if init is not None:
        if not (np.isfinite(strength) and 0.0 < strength <= 1.0):
            raise MotionsError(f"strength must be in (0, 1], got {strength}")
        t0 = int(round(float(strength) * (schedule.num_steps - 1)))
    pairs = timestep_pairs(schedule, steps, sampler, start=t0)
    if noise is None:
        x = rng.standard_normal(shape)
    else:
        x = np.asarray(noise, dtype=np.float64)
        if x.shape != shape:
            raise MotionsError(f"noise must have shape {shape}, got {x.shape}")
    if init is not None:
        x0_init = np.asarray(init, dtype=np.float64)
        if x0_init.shape != shape or not np.all(np.isfinite(x0_init)):
            raise MotionsError(f"init must be finite of shape {shape}, got {x0_init.shape}")
        ab = schedule.alpha_bar(t0)
        x = np.sqrt(ab) * x0_init + np.sqrt(1.0 - ab) * x
    stochastic = sampler is Sampler.DDPM or (sampler is Sampler.DDIM and eta > 0)
    history: tuple[np.ndarray, float] | None = None  # DPM-Solver++: (x0_hat, h) of the last step
    log.debug("sampling %s x%d (%s, eta=%g, %s)", shape, len(pairs), sampler.value, eta, prediction.value)
    for i, (t, t_prev) in enumerate(pairs):
        out = np.asarray(denoise(x.astype(np.float32), t), dtype=np.float64)
        if out.shape != shape:
            raise MotionsError(f"denoise returned shape {out.shape} at t={t}, expected {shape}")
        if prediction is Prediction.X0:
            x0 = out
        else:
            x0 = x0_from_eps(schedule, x, t, out)
        if clip_x0 is not None:
            x0 = np.clip(x0, -clip_x0, clip_x0)
        if t_prev < 0:
            x = x0
        elif sampler is Sampler.DPMPP_2M:
            x_next = dpmpp_2m_step(schedule, x, t, t_prev, x0, history)
            history = (x0, dpm_lambda(schedule, t_prev) - dpm_lambda(schedule, t))
            x = x_next
        elif sampler is Sampler.DDPM:
            mean, var = posterior_mean_variance(schedule, x0, x, t, t_prev)
            x = mean + np.sqrt(var) * rng.standard_normal(shape)
        else:
            if prediction is Prediction.EPS and clip_x0 is None:
                eps = out
            else:
                eps = eps_from_x0(schedule, x, t, x0)
            ab_p = schedule.alpha_bar(t_prev)
            sigma = ddim_sigma(schedule, t, t_prev, eta)
            x = np.sqrt(ab_p) * x0 + np.sqrt(max(1.0 - ab_p - sigma * sigma, 0.0)) * eps
            if stochastic:
                x = x + sigma * rng.standard_normal(shape)
        if guide is not None and t_prev >= 0:
            x = np.asarray(guide(x, t_prev), dtype=np.float64)
            if x.shape != shape:
                raise MotionsError(f"guide returned shape {x.shape} at t={t_prev}, expected {shape}")
        if progress is not None:
            progress(i + 1, len(pairs))
    return x.astype(np.float32)


# --------------------------------------------------------------------------- guidance


def guided_denoiser(denoise_at: Callable[[np.ndarray, int, np.ndarray], np.ndarray], alpha: float,
                    guidance: float) -> Callable[[np.ndarray, int], np.ndarray]:
    """Classifier-free guidance on the style (Ho & Salimans 2022; as MDM / SMooDi use it).

    ``denoise_at(x_t, t, alpha_rows)`` runs the denoiser with a per-row α (B,). The
    content branch (α = 0) is the model with the style dropped, so

        x̂0 = x̂0(α = 0) + guidance · (x̂0(α) − x̂0(α = 0))

    ``guidance`` 1 is one plain call at α (no extra cost); otherwise both are evaluated in
    one call of batch 2B (the unconditioned rows first). Returns ``denoise(x_t, t)`` for
    :func:`sample`."""
    if not (np.isfinite(guidance) and guidance >= 0):
        raise MotionsError(f"guidance must be >= 0, got {guidance}")

    def denoise(x_t: np.ndarray, t: int) -> np.ndarray:
        b = x_t.shape[0]
        if guidance == 1.0 or alpha == 0.0:
            return denoise_at(x_t, t, np.full((b,), alpha, np.float32))
        a = np.concatenate([np.zeros(b, np.float32), np.full(b, alpha, np.float32)])
        out = np.asarray(denoise_at(np.concatenate([x_t, x_t]), t, a), dtype=np.float64)
        return out[:b] + guidance * (out[b:] - out[:b])

    return denoise


# ----------------------------------------------------------------------------- ILVR


def temporal_lowpass(x: np.ndarray, factor: int) -> np.ndarray:
    """ILVR's low-pass filter φ_N along time: (..., T, D) → (..., T, D).

    Box-average of ``factor`` consecutive frames (the last block may be shorter), then
    linear interpolation from the block centres back to every frame (SinMDM's
    down-sample / up-sample pair). ``factor`` 1 returns x."""
    x = np.asarray(x, dtype=np.float64)
    if factor < 1:
        raise MotionsError(f"low-pass factor must be >= 1, got {factor}")
    if factor == 1:
        return x.copy()
    t = x.shape[-2]
    nb = -(-t // factor)
    blocks = np.stack([x[..., i * factor:min((i + 1) * factor, t), :].mean(axis=-2) for i in range(nb)], axis=-2)
    centres = np.array([(i * factor + min((i + 1) * factor, t) - 1) / 2.0 for i in range(nb)])
    frames = np.arange(t, dtype=np.float64)
    lo = np.clip(np.searchsorted(centres, frames, side="right") - 1, 0, max(nb - 2, 0))
    hi = np.minimum(lo + 1, nb - 1)
    span = np.where(hi > lo, centres[hi] - centres[lo], 1.0)
    w = np.clip((frames - centres[lo]) / span, 0.0, 1.0)[:, None]
    return blocks[..., lo, :] * (1.0 - w) + blocks[..., hi, :] * w


def ilvr_guide(reference: np.ndarray, schedule: Schedule, factor: int, rng: np.random.Generator,
               stop_below: int = 0) -> Callable[[np.ndarray, int], np.ndarray]:
    """ILVR conditioning (Choi et al. 2021) as a :func:`sample` ``guide``:

        x_{t'} ← x_{t'} − φ_N(x_{t'}) + φ_N(q_sample(y, t'))

    so the sample's low frequencies follow the reference y (B or 1, T, D) (normalised
    features) while its high frequencies come from the model — SinMDM's harmonisation.
    Steps with t' < ``stop_below`` are left free (the last details)."""
    y = np.asarray(reference, dtype=np.float64)

    def guide(x: np.ndarray, t_prev: int) -> np.ndarray:
        if t_prev < stop_below:
            return x
        ab = schedule.alpha_bar(t_prev)
        y_t = np.sqrt(ab) * y + np.sqrt(1.0 - ab) * rng.standard_normal(np.broadcast_shapes(y.shape, x.shape))
        return x - temporal_lowpass(x, factor) + temporal_lowpass(y_t, factor)

    return guide
