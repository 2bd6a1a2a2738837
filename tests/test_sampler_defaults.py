"""Sampler defaults have one home: ``diffusion.SamplerDefaults`` and the constants beside it.

A bundle's manifest names its ``sampler_defaults``; ``Manifest.sampler_defaults`` reads them
strictly (a typed error naming the manifest and the field) and every reader takes them from
there. The last test scans the source for a default written out as a literal anywhere else.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from conftest import REPO
from motions_runtime import diffusion as dif
from motions_runtime.bundle import BundleError, Manifest, load_bundle_manifest
from motions_runtime.errors import FormatError
from motions_runtime.stylize import resolve_settings

BUNDLES = sorted(p.parent for p in REPO.glob("models/bundles*/*/manifest.json"))


def _manifest_dict(bundle: Path) -> dict:
    return json.loads((bundle / "manifest.json").read_text())


@pytest.mark.parametrize("bundle", BUNDLES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_committed_bundles_load_their_sampler_defaults(bundle):
    m = load_bundle_manifest(bundle)
    assert isinstance(m.sampler_defaults, dif.SamplerDefaults)
    assert m.sampler_defaults.to_dict() == _manifest_dict(bundle)["sampler_defaults"]
    assert m.to_dict()["sampler_defaults"] == _manifest_dict(bundle)["sampler_defaults"]


def test_new_bundles_name_dpm_solver_and_the_settings_round_trip():
    d = dif.SamplerDefaults()
    assert (d.sampler, d.steps) == (dif.Sampler.DPMPP_2M.value, dif.DEFAULT_DPM_STEPS)
    assert dif.SamplerDefaults.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    other = dif.SamplerDefaults("ddim", 7, 0.5, 0.25, 2.0)
    assert dif.SamplerDefaults.from_dict(other.to_dict()) == other


def test_a_manifest_without_guidance_loads_through_the_legacy_default():
    bundle = BUNDLES[0]
    d = _manifest_dict(bundle)
    del d["sampler_defaults"]["guidance"]
    m = Manifest.from_dict(d, bundle)
    assert m.sampler_defaults.guidance == dif.LEGACY_SAMPLER_DEFAULTS["guidance"]
    assert m.to_dict()["sampler_defaults"]["guidance"] == dif.LEGACY_SAMPLER_DEFAULTS["guidance"]
    d["sampler_defaults"].pop("alpha")  # only the legacy keys may be missing
    with pytest.raises(BundleError, match=r"manifest\.json: sampler_defaults: missing key 'alpha'"):
        Manifest.from_dict(d, bundle)


@pytest.mark.parametrize("field, value, want", [
    ("sampler", "euler", "one of"),
    ("steps", "ten", "an integer in 1..1000"),
    ("steps", 1001, "an integer in 1..1000"),             # longer than the schedule
    ("steps", True, "an integer"),
    ("eta", -0.5, "a number >= 0"),
    ("alpha", 1.5, "a number in 0..1"),
    ("guidance", 11, "a number in 0..10"),
    ("guidance", "1", "a number in 0..10"),
])
def test_a_bad_field_is_one_bundle_error_naming_the_manifest_and_field(field, value, want):
    bundle = BUNDLES[0]
    d = _manifest_dict(bundle)
    d["sampler_defaults"][field] = value
    with pytest.raises(BundleError) as e:
        Manifest.from_dict(d, bundle)
    msg = str(e.value)
    assert msg.startswith(str(bundle / "manifest.json") + ": ") and "\n" not in msg
    assert f"sampler_defaults.{field} must be {want}" in msg


def test_from_dict_outside_a_manifest_is_a_format_error():
    with pytest.raises(FormatError, match="sampler_defaults must be a JSON object, got list"):
        dif.SamplerDefaults.from_dict([1, 2])


def test_resolve_settings_takes_every_default_from_the_manifest():
    bundle = BUNDLES[0]
    d = _manifest_dict(bundle)
    d["sampler_defaults"] = {"sampler": "ddim", "steps": 7, "eta": 0.5, "alpha": 0.25, "guidance": 2.0}
    m = Manifest.from_dict(d, bundle)
    s = resolve_settings(m, frames=None, variations=1, seed=0, alpha=None, steps=None, sampler=None, eta=None,
                         in_place=False)
    assert (s.sampler, s.steps, s.eta, s.alpha, s.guidance) == (dif.Sampler.DDIM, 7, 0.5, 0.25, 2.0)
    s = resolve_settings(m, frames=None, variations=1, seed=0, alpha=None, steps=None, sampler="ddpm", eta=None,
                         in_place=False)
    assert s.steps == m.build_schedule().num_steps  # DDPM walks every step


# ------------------------------------------------------------------ no literal defaults elsewhere
#: The home of the defaults: the only file allowed to write them as literals.
HOME = "runtime/diffusion.py"
#: Files being rewritten elsewhere right now (2026-12-21), still with literal defaults; to be
#: emptied once they take them from the home.
PENDING = {"training/train_character.py"}

_END = r"(?=\s*(?:[,)\]}#;]|$))"          # the literal is the whole value
_ONE = r"1(?:\.0*)?"
_KW = r"(?<![\"'\w])"                     # a name, not inside a string
_ASSIGN = r"\s*(?::\s*\w+(?:\s*\|\s*None)?\s*)?=\s*"   # `name=`, `name: type =`
#: What a sampler default written out looks like (names, then the value they default to).
LITERAL_DEFAULTS = {
    "guidance / alpha = 1": rf"{_KW}\b(?:guidance|alpha){_ASSIGN}{_ONE}{_END}",
    "'guidance' / 'alpha' key, 1": rf"[\"'](?:guidance|alpha)[\"']\s*[,:]\s*{_ONE}{_END}",
    "sampler steps = 50 / 10": rf"{_KW}\b(?:steps|sample_steps){_ASSIGN}(?:50|10){_END}",
    "'steps' key, 50 / 10": rf"[\"'](?:steps|sample_steps)[\"']\s*[,:]\s*(?:50|10){_END}",
    "schedule of 1000": rf"{_KW}\bnum_steps{_ASSIGN}1000{_END}|\b(?:cosine|linear)_schedule\(\s*1000\s*[,)]",
    "sampler name as a default": rf"{_KW}\bsampler\s*:\s*\w+(?:\s*\|\s*None)?\s*=\s*[\"'](?:ddim|dpmpp_2m|ddpm)[\"']",
    "CLI option default": (r"[\"']--(?:guidance|alpha|steps|sample-steps|sampler)[\"']"
                           r"(?:[^()]|\([^()]*\))*?default=\[?"
                           rf"(?:(?:{_ONE}|50|10){_END}|[\"'](?:ddim|dpmpp_2m)[\"'])"),
    "JS fallback": rf"\b(?:guidance|alpha|steps)\s*(?:\?\?|\|\|)\s*(?:{_ONE}|50|10){_END}",
}
_RX = re.compile("|".join(f"(?:{p})" for p in LITERAL_DEFAULTS.values()), re.M)


def _sources() -> list[Path]:
    files = [p for d in ("runtime", "training", "export", "benchmarks") for p in (REPO / d).rglob("*.py")]
    return sorted(files + list((REPO / "clients" / "js").glob("*.mjs")))


def literal_defaults(text: str) -> list[tuple[int, str]]:
    """(line, match) of every sampler default written as a literal in ``text``."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(0)) for m in _RX.finditer(text)]


def test_the_scan_finds_each_form_and_passes_unrelated_numbers():
    flagged = ['guidance=1.0)', 'alpha: float = 1.0,', 'd.get("guidance", 1.0)', '{"alpha": 1.0}', 'steps=50)',
               'sample_steps: int = 50  # DDIM', 'dif.cosine_schedule(1000)', 'num_steps: int = 1000,',
               'sampler: str = "ddim")', 'm.add_argument("--steps", type=int, default=50, help="x (y)")',
               'add_argument("--guidance", type=float,\n    default=1.0,', 'const a = args.alpha ?? 1.0;']
    for s in flagged:
        assert literal_defaults(s), s
    passed = ['steps: int = 1000  # training budget', 'alpha=1 - decay)', '("alpha=1, plain AdaIN", 1.0)',
              'intensity: float = 1.0', 'sampler="ddim", steps=steps', 'guidance=1.5)', 'steps=500)',
              'alpha=dif.DEFAULT_ALPHA)', 'cosine_schedule(100)', 'add_argument("--seeds", type=int, default=10)']
    for s in passed:
        assert not literal_defaults(s), s


def test_no_sampler_default_is_written_out_outside_its_home():
    rel = {p: p.relative_to(REPO).as_posix() for p in _sources()}
    assert HOME in rel.values() and PENDING <= set(rel.values())
    found = [f"{r}:{line}: {text.strip()[:80]}" for p, r in rel.items() if r != HOME and r not in PENDING
             for line, text in literal_defaults(p.read_text(encoding="utf-8"))]
    assert not found, ("sampler defaults written out; take them from motions_runtime.diffusion "
                       "(SamplerDefaults, DEFAULT_*):\n" + "\n".join(found))
