"""Motion prompts recognised by their measured traits (``style_bank.TraitTable``): the table's
arrays in the bank file, the real takes it recognises and the clips it leaves to the encoder."""

import numpy as np
import pytest

from motions_runtime.bundle import BundleError
from motions_runtime.errors import MotionsError
from motions_runtime.prompt_encoding import Prompt, PromptEncoder
from motions_runtime.style_bank import TRAIT_MATCH, StyleBank, TraitTable, load_bank
from motions_runtime.style_traits import TRAIT_NAMES

from conftest import shared

T = len(TRAIT_NAMES)
NC_HUMAN = "models/bundles-nc/canonical-human-walk"


def _table() -> TraitTable:
    mean = np.zeros((3, T))
    mean[1, 0], mean[2, 4] = 10.0, 2.0
    return TraitTable(("normal", "elderly", "active"), ("walk", "walk", "run"), mean, np.ones(T))


def _bank(rng, table=None) -> StyleBank:
    label = np.repeat(rng.normal(size=(3, 8)), 2, axis=0)
    f_p = rng.normal(size=(6, 4))
    return StyleBank(rng.normal(size=(6, 8)), f_p, f_p, np.abs(f_p) + 1, ("normal",) * 2 + ("elderly",) * 2
                     + ("active",) * 2, label, 0.5, table)


def test_report_recognises_the_nearest_style_within_the_bound():
    t = _table()
    x = np.zeros(T)
    x[0] = 10.0 + 0.1                                      # 0.1 SD off trait 0 of the elderly mean
    r = t.report(x)
    assert r.basis == "traits" and r.styles[0][0] == "elderly" and r.styles[0][1] > 0.99
    assert r.distance == pytest.approx(0.1 / np.sqrt(T))
    x[0] = 5.0                                             # halfway: farther than the bound from both
    assert np.sqrt(25 / T) > TRAIT_MATCH and t.report(x) is None


def test_bank_file_round_trip_with_the_table(rng, tmp_path):
    bank = _bank(rng, _table())
    np.savez(tmp_path / "b.npz", **bank.to_arrays())
    back = load_bank(tmp_path / "b.npz")
    assert back.traits.styles == bank.traits.styles and back.traits.contents == ("walk", "walk", "run")
    np.testing.assert_allclose(back.traits.mean, bank.traits.mean)
    assert load_bank_without(tmp_path, bank.with_traits(None)).traits is None
    # the style vector of a style is its phrases' label row
    np.testing.assert_allclose(bank.style_vector({"elderly": 1.0}), bank.label[2], atol=1e-6)


def load_bank_without(tmp_path, bank):
    np.savez(tmp_path / "c.npz", **bank.to_arrays())
    return load_bank(tmp_path / "c.npz")


@pytest.mark.parametrize("edit, match", [
    (lambda a: a.pop("trait_scale"), "lacks"),
    (lambda a: a.update(trait_styles=a["trait_styles"][:2]), "disagree in rows"),
    (lambda a: a.update(trait_mean=np.zeros((3, T), np.float32) * np.nan), "NaN"),
    (lambda a: a.update(trait_scale=-np.ones(T, np.float32)), "positive"),
    (lambda a: a.update(trait_mean=np.zeros((3, 2), np.float32)), "trait table"),
])
def test_bad_tables_are_one_bundle_error(rng, tmp_path, edit, match):
    arrays = _bank(rng, _table()).to_arrays()
    edit(arrays)
    np.savez(tmp_path / "b.npz", **arrays)
    with pytest.raises(BundleError, match=match):
        load_bank(tmp_path / "b.npz")


def test_permissive_bundles_carry_no_table(rng):
    from motions_export.bundle import NONCOMMERCIAL_LICENSE, PERMISSIVE_LICENSE
    from motions_export.rebank import bank_with_traits

    real = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
    label = rng.normal(size=(7, 8))
    bank = StyleBank(rng.normal(size=(7, 8)), label[:, :4], label[:, :4], np.ones((7, 4)), real, label)
    assert bank_with_traits(bank, PERMISSIVE_LICENSE).traits is None
    assert set(bank_with_traits(bank, NONCOMMERCIAL_LICENSE).traits.styles) == set(real)
    assert load_bank("models/bundles/spearman-walk/style_bank.npz").traits is None


@pytest.fixture(scope="module")
def nc_encoder():
    from motions_runtime.bundle import verify_bundle

    return PromptEncoder(verify_bundle(NC_HUMAN))


@pytest.mark.parametrize("name, style", [("dataset-2_walk_elderly_010.bvh", "elderly"),
                                         ("dataset-2_run_youthful_006.bvh", "youthful"),
                                         ("dataset-2_wave-both-hands_masculine_003.bvh", "masculine")])
def test_held_out_real_takes_reach_their_style_by_their_traits(nc_encoder, name, style):
    code = nc_encoder.encode(Prompt.motion(shared("human", "bandai-namco-2", name)))
    assert code.report.basis == "traits" and code.report.styles[0][0] == style
    # the code is the bank's code of that style, as its text prompt gets (not the clip's own)
    f_p, mu, sigma = nc_encoder.bank.lookup(nc_encoder.bank.style_vector(code.report.styles), k=8, temperature=0.05)
    np.testing.assert_allclose(code.mu, mu, atol=1e-5)


def test_a_clip_of_another_performer_goes_through_the_encoder(nc_encoder):
    code = nc_encoder.encode(Prompt.motion("data/human/cmu/01_01.bvh"))
    assert code.report.basis == "embedding" and code.z is None
