"""The matching engine (runtime/matching.py through ``stylize``): a character with no trained
bundle stylizes torch-free, ``data`` marks the bundles, and the torch CLIs without torch
say in one line what to install."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO

CAMEL = REPO / "data" / "characters" / "zeroad" / "camel.glb"            # no bundle fits it
SPEARMAN = REPO / "data" / "characters" / "zeroad" / "human_male_spearman.glb"  # a biped (spearman-walk fits)


def _stylize(path, text, **kw):
    from motions_runtime.stylize import Prompt, stylize

    choices = []
    motions = stylize(path, None, Prompt.text(text), on_engine=choices.append, **kw)
    return motions, choices[0]


def test_cli_falls_back_to_matching_and_writes_a_valid_glb(tmp_path):
    """The whole CLI call with ``import torch`` made impossible (tests/torchless.py)."""
    from gltf_validator import available, validate_many

    from motions_runtime.formats.gltf import read_gltf

    out = tmp_path / "camel_old.glb"
    r = subprocess.run([sys.executable, str(REPO / "tests" / "torchless.py"), "-m", "motions_runtime.cli", "stylize",
                        str(CAMEL), "--style", "an old camel", "--variations", "2", "--seconds", "2", "-o", str(out)],
                       capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    engine = [line for line in r.stdout.splitlines() if line.startswith("engine:")]
    assert len(engine) == 1 and engine[0].startswith("engine: matching (no trained bundle fits")
    assert f"motions-train character {CAMEL} --animation walk --out runs/camel-walk" in engine[0]
    ch = read_gltf(out)
    new = [ch.animations[f"stylized_an_old_camel_{i}"] for i in range(2)]
    assert set(read_gltf(CAMEL).animations) < set(ch.animations)           # the originals are kept
    assert [m.num_frames for m in new] == [60, 60]                           # 2 s at 30 fps
    assert not np.allclose(new[0].local_rot, new[1].local_rot, atol=1e-3)   # variations differ
    if available() is None:
        report = validate_many([out])[0]
        assert report["numErrors"] == 0, report["errors"][:3]


def test_seeded_variations_and_the_profile_direction():
    """Same seed, same clip; another seed, another clip; the 'old' profile leans the torso
    forward against the clip's own style (alpha 0), measured by the real-style traits."""
    from motions_runtime.style_traits import traits

    a, choice = _stylize(SPEARMAN, "an old man walking", engine="matching", frames=90, seed=3)
    b, _ = _stylize(SPEARMAN, "an old man walking", engine="matching", frames=90, seed=3)
    c, _ = _stylize(SPEARMAN, "an old man walking", engine="matching", frames=90, seed=4)
    plain, _ = _stylize(SPEARMAN, "an old man walking", engine="matching", frames=90, seed=3, alpha=0.0)
    assert (choice.engine, choice.style, choice.clip, choice.fallback) == ("matching", "old", "walk", False)
    assert np.array_equal(a[0].local_rot, b[0].local_rot)
    assert np.abs(a[0].local_rot - c[0].local_rot).max() > 0.05
    old, neutral = traits(a[0]), traits(plain[0])
    # the profile bends the spine 32 deg forward: measured +22.6 deg torso pitch (-2.0 -> 20.6)
    assert old.torso_pitch > neutral.torso_pitch + 10.0


def test_diffusion_without_a_bundle_names_the_train_command(tmp_path, capsys):
    from motions_runtime.cli import main

    rc = main(["stylize", str(CAMEL), "--style", "sad", "--engine", "diffusion", "-o", str(tmp_path / "x.glb")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no bundle fits" in err[0]
    assert "motions-train character" in err[0] and "--bundle models/bundles/camel-walk" in err[0]
    assert not (tmp_path / "x.glb").exists()
    # sampler settings are the diffusion engine's: refused, not ignored
    rc = main(["stylize", str(SPEARMAN), "--style", "sad", "--engine", "matching", "--steps", "5",
               "-o", str(tmp_path / "y.glb")])
    assert rc == 2 and "matching engine takes no ['steps']" in capsys.readouterr().err


def test_pick_clip_takes_a_locomotion_cycle():
    from motions_runtime.formats.gltf import read_gltf
    from motions_runtime.matching import GenMMError, pick_clip

    zeroad = REPO / "data" / "characters" / "zeroad"
    assert pick_clip(read_gltf(zeroad / "horse.glb").animations).name == "walk"
    assert pick_clip(read_gltf(zeroad / "mastiff_dog.glb").animations).name == "run"      # no walk
    assert pick_clip(read_gltf(zeroad / "hawk.glb").animations).name == "flight"
    wuson = read_gltf(REPO / "data" / "characters" / "wuson" / "Testwuson.glb").animations
    assert pick_clip(wuson).name == "Wuson_Walk"
    with pytest.raises(GenMMError, match="Wuson_Bind' has 1 frames"):
        pick_clip(wuson, "Wuson_Bind", "Testwuson.glb")
    with pytest.raises(GenMMError, match="no animation 'swim'"):
        pick_clip(wuson, "swim")


def test_data_marks_the_characters_with_a_bundle(capsys):
    from motions_runtime.cli import main

    assert main(["data"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[-1] == "bundle"
    rows = {tuple(line.split()[:3]): line.split()[-1] for line in lines[1:] if line.split()[1:2] == ["character"]}
    assert rows[("characters/zeroad/horse.glb", "character", "walk")] == "horse-walk"
    assert rows[("characters/wuson/Testwuson.glb", "character", "Wuson_Walk")] == "wuson-walk"
    assert rows[("characters/zeroad/camel.glb", "character", "walk")] == "-"
    marked = {f for (f, _, _), b in rows.items() if b != "-"}
    summary = [line for line in lines if "characters have a trained bundle" in line]
    assert summary and summary[0].startswith(f"{len(marked)} of {len({f for f, _, _ in rows})} characters")
    assert "motions-train character FILE --animation CLIP --out RUN" in summary[0]


@pytest.mark.parametrize("module,prog,extra", [("motions_training.cli", "motions-train", "train"),
                                               ("motions_export.cli", "motions-export", "export")])
def test_torch_clis_without_torch_print_one_line(module, prog, extra):
    code = (f"import sys; sys.modules['torch'] = None\n"
            f"from {module} import main\nraise SystemExit(main(['--help']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert r.stderr.startswith(f"{prog}: error: torch is not installed")
    assert f'pip install -c constraints.txt ".[{extra}]"' in r.stderr


def test_matching_engine_takes_a_bundles_bank_and_fitted_profiles(tmp_path):
    """--engine matching --bundle NC: the non-commercial bank reaches a real style and the
    bundle's style_profiles.json gives its fitted profile (torso forward for elderly)."""
    from motions_runtime.matching import prompt_style
    from motions_runtime.prompt_encoding import Prompt

    nc = REPO / "models" / "bundles-nc" / "fox-walk"
    got = prompt_style(Prompt.text("a frail old grandmother shuffling along"), bank_dir=nc)
    assert got.style == "elderly" and got.profile is not None and got.profile.torso_pitch > 0
    assert prompt_style(Prompt.text("walking normally"), bank_dir=nc).style == "neutral"   # the clip as it is
    # the permissive default bank has no fitted profiles
    assert prompt_style(Prompt.text("a frail old grandmother shuffling along")).profile is None
