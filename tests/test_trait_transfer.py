"""A motion prompt carries its own measured traits (``style_profiles.transfer_profile``,
``stylize --motion-traits transfer``): a profile fitted on the character's clip to the
prompt's traits minus the normal takes', on real held-out takes of a style the table is told
nothing about."""

import numpy as np
import pytest

from motions_runtime.errors import MotionsError
from motions_runtime.formats import load_motion
from motions_runtime.style_bank import TraitTable
from motions_runtime.style_profiles import fitting_form, profile_change, transfer_profile
from motions_runtime.style_traits import TRAIT_NAMES, traits

from conftest import REPO, shared

HUMAN = REPO / "models/bundles-nc/characters/canonical_human_walk.glb"
HUMAN_CLIP = "dataset-2_walk_normal_001[30:270]"
SPEARMAN = REPO / "data/characters/zeroad/human_male_spearman.glb"
NC_HUMAN = REPO / "models/bundles-nc/canonical-human-walk"


def _without(table: TraitTable, style: str) -> TraitTable:
    keep = [i for i, s in enumerate(table.styles) if s != style]
    return TraitTable(tuple(table.styles[i] for i in keep), tuple(table.contents[i] for i in keep), table.mean[keep],
                      table.scale)


def test_an_unlabelled_style_is_carried_by_its_traits():
    """Elderly left out of the table: a held-out elderly take's traits (measured: torso
    +1.0 SD, head forward +1.3, arm swing -1.0 against the normal walks), carried onto the
    canonical human's clip, bend its torso and head forward and shorten its arm swing (the
    fitted change agrees with the asked one: cosine measured 0.99)."""
    from motions_runtime.prompt_encoding import canonical_prompt_motion
    from motions_training.real_styles import real_trait_table

    take = shared("human", "bandai-namco-2", "dataset-2_walk_elderly_010.bvh")
    table = _without(real_trait_table(), "elderly")
    assert "elderly" not in table.styles
    t = traits(canonical_prompt_motion(take, 30.0, 240)).vector()
    ref = load_motion(HUMAN, HUMAN_CLIP).resample(30.0)
    carried = transfer_profile(t, table, ref)
    sd = dict(zip(TRAIT_NAMES, carried.reached / carried.scale))
    asked = dict(zip(TRAIT_NAMES, carried.target / carried.scale))
    assert asked["torso_pitch"] > 0.7 and asked["head_forward"] > 0.7 and asked["arm_swing"] < -0.7  # the take
    assert sd["torso_pitch"] > 0.7 and sd["head_forward"] > 0.7 and sd["arm_swing"] < -0.7
    cos = carried.reached @ (carried.target / carried.scale ** 2) / (
        np.linalg.norm(carried.reached / carried.scale) * np.linalg.norm(carried.target / carried.scale))
    assert cos > 0.9
    # the same numbers as fitting it by hand, and a profile a file can hold
    np.testing.assert_allclose(profile_change([fitting_form(ref)], carried.profile), carried.reached)
    assert carried.profile.standing and "torso_pitch" in carried.describe(top=8)


def test_a_table_without_normal_takes_is_refused():
    table = TraitTable(("elderly",), ("walk",), np.zeros((1, len(TRAIT_NAMES))), np.ones(len(TRAIT_NAMES)))
    with pytest.raises(MotionsError, match="no 'normal' takes"):
        transfer_profile(np.zeros(len(TRAIT_NAMES)), table, load_motion(SPEARMAN, "walk"))


def test_stylize_carries_a_motion_prompt_onto_a_biped_and_not_a_quadruped():
    """Through ``matching.prompt_style`` with the non-commercial human bank: the spearman gets
    the prompt's own traits (MEASURED_STYLE), the horse the style the lookup reached, and
    ``nearest`` keeps the lookup's style on the biped too."""
    from motions_runtime.matching import MEASURED_STYLE, prompt_style
    from motions_runtime.prompt_encoding import Prompt

    take = shared("human", "bandai-namco-2", "dataset-2_walk_youthful_010.bvh")
    prompt = Prompt.motion(take)
    walk = load_motion(SPEARMAN, "walk")
    carried = prompt_style(prompt, bank_dir=NC_HUMAN, example=walk)
    assert carried.style == MEASURED_STYLE and carried.transfer is not None
    assert carried.transfer.content.startswith("walk")
    horse = load_motion(REPO / "data/characters/zeroad/horse.glb", "walk")
    assert prompt_style(prompt, bank_dir=NC_HUMAN, example=horse).style == "youthful"
    assert prompt_style(prompt, bank_dir=NC_HUMAN, example=walk, motion_traits="nearest").style == "youthful"
