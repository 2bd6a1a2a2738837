"""The prompt bank: soft top-k lookup, the style-phrase term, round trips."""

import numpy as np
import pytest

from motions_runtime.errors import MotionsError
from motions_runtime.style_bank import StyleBank


def _bank(rng, text_weight=0.0):
    proj = rng.normal(size=(6, 8))
    label = np.repeat(rng.normal(size=(2, 8)), 3, axis=0)
    f_p = np.arange(6, dtype=np.float32)[:, None] * np.ones((6, 4))
    return StyleBank(proj, f_p, f_p + 10, f_p + 20, ("a",) * 3 + ("b",) * 3, label, text_weight)


def test_lookup_returns_the_nearest_entry_at_low_temperature(rng):
    bank = _bank(rng)
    f_p, mu, sigma = bank.lookup(bank.proj[4] * 3.0, k=3, temperature=1e-4)
    assert np.allclose(f_p, 4) and np.allclose(mu, 14) and np.allclose(sigma, 24)
    f_p, _, _ = bank.lookup(bank.proj[4], k=6, temperature=100.0)  # ~uniform average
    assert abs(float(f_p[0]) - 2.5) < 0.1


def test_style_phrase_term_steers_to_the_labelled_style(rng):
    bank = _bank(rng, text_weight=1.0)
    z = bank.label[4]  # the phrases of style "b"
    assert {s for s, _ in bank.nearest_styles(z, 3)} == {"b"}
    f_p, _, _ = bank.lookup(z, k=3, temperature=0.05)
    assert 3 <= float(f_p[0]) <= 5


def test_round_trip_and_errors(rng):
    bank = _bank(rng, 0.5)
    back = StyleBank.from_arrays(bank.to_arrays())
    assert back.styles == bank.styles and back.text_weight == 0.5
    assert np.allclose(back.proj, bank.proj) and np.allclose(back.label, bank.label)
    # read back, the unit rows are the same bytes (a rebank of a fresh export is a no-op)
    for a, b in zip(bank.to_arrays().values(), back.to_arrays().values()):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(np.linalg.norm(bank.proj, axis=1), 1.0, atol=1e-6)
    old = {k: v for k, v in bank.to_arrays().items() if k not in ("label", "text_weight")}
    assert StyleBank.from_arrays(old).text_weight == 0.0  # banks written before the phrase term
    with pytest.raises(MotionsError):
        bank.lookup(np.ones(3))
    with pytest.raises(MotionsError):
        StyleBank(bank.proj, bank.f_p[:2], bank.mu, bank.sigma, bank.styles)
