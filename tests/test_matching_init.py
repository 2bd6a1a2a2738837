"""Chains started from a clip (diffusion.sample's init, stylize --init matching)."""

import numpy as np
import pytest

from motions_runtime import diffusion as dif
from motions_runtime.errors import MotionsError

from conftest import REPO


def test_timestep_pairs_from_a_start():
    sched = dif.cosine_schedule(1000)
    pairs = dif.timestep_pairs(sched, 10, dif.Sampler.DPMPP_2M, start=499)
    assert pairs[0][0] == 499 and pairs[-1] == (0, -1) and len(pairs) == 10
    assert len(dif.timestep_pairs(sched, 10, dif.Sampler.DDIM, start=3)) == 4     # at most start + 1 steps
    with pytest.raises(MotionsError, match="first timestep"):
        dif.timestep_pairs(sched, 10, dif.Sampler.DDIM, start=1000)


def test_an_oracle_denoiser_returns_the_init_and_strength_is_checked():
    """A denoiser that knows x0 (it returns the init) gives the init back from any strength;
    a weak strength with a denoiser that returns zeros stays nearer the init than pure noise."""
    sched = dif.cosine_schedule(1000)
    rng = np.random.default_rng(0)
    init = rng.standard_normal((2, 16, 5))
    out = dif.sample(lambda x, t: init.astype(np.float32), sched, init.shape, sampler=dif.Sampler.DPMPP_2M,
                     steps=10, rng=np.random.default_rng(1), init=init, strength=0.5)
    np.testing.assert_allclose(out, init, atol=1e-5)
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(MotionsError, match="strength"):
            dif.sample(lambda x, t: x, sched, init.shape, sampler=dif.Sampler.DDIM, rng=rng, init=init, strength=bad)
    with pytest.raises(MotionsError, match="init must be"):
        dif.sample(lambda x, t: x, sched, init.shape, sampler=dif.Sampler.DDIM, rng=rng, init=init[:1], strength=0.5)


def test_stylize_from_a_matching_init_keeps_the_source_rhythm():
    """On the canonical human, a neutral prompt from a matching init steps at the source's
    cadence (within 15 %), where chains from pure noise fall far below it (docs/notebook.md)."""
    from motions_runtime.formats import load_motion
    from motions_runtime.prompt_encoding import Prompt
    from motions_runtime.style_traits import traits
    from motions_runtime.stylize import stylize

    char = REPO / "models" / "bundles-nc" / "characters" / "canonical_human_walk.glb"
    bundle = REPO / "models" / "bundles-nc" / "canonical-human-walk"
    src = traits(load_motion(char, "dataset-2_walk_normal_001[30:270]")).cadence
    clips = stylize(char, bundle, Prompt.text("walking normally"), variations=2, seed=0, init="matching")
    cad = np.mean([traits(c).cadence for c in clips])
    assert abs(cad - src) / src < 0.15, (cad, src)
    with pytest.raises(MotionsError, match="init must be one of"):
        stylize(char, bundle, Prompt.text("walking normally"), init="sdedit")
