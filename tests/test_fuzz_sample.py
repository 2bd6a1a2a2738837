"""A 300-case sample of the input fuzzer (benchmarks/fuzz_inputs.py): every mutated glb /
gltf / bvh / DeepMimic / egg / manifest / image / GIF / style bank either loads or fails with
one one-line ``MotionsError``, within the per-case CPU and memory caps, without changing its
input or leaving a partial output; concurrent writers leave one writer's whole file, a
SIGINT / SIGTERM at any instant leaves the whole output or none with exit 130 / 143 and one
line, hostile ``MOTIONS_*`` variables give a working command or one line naming them. The
10 000-case run and its table are in docs/reliability.md; each failure it found is a test
in test_hostile_*.py."""

from __future__ import annotations

import importlib.util
import os
import sys

import pytest

from conftest import REPO

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (hasattr(os, "fork") and sys.platform.startswith("linux")),
                       reason="the harness forks one process per case (Linux)"),
]


def _harness():
    spec = importlib.util.spec_from_file_location("fuzz_inputs", REPO / "benchmarks" / "fuzz_inputs.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_inputs"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_fuzz_sample_300_cases(tmp_path):
    pytest.importorskip("PIL")
    pytest.importorskip("imageio")
    F = _harness()
    seeds = F.build_seeds(tmp_path)
    cases = F.generate(300, 12, seeds)
    assert {c.kind for c in cases} == set(F.KINDS)
    results = F.run_cases(cases, tmp_path / "work", workers=2, time_cap=20.0, mem_cap=3 << 30)
    assert len(results) == 300
    bad = [r for r in results if r.outcome not in ("ok", "error")]
    assert not bad, [(r.kind, r.outcome, r.what, r.message[:160], r.where) for r in bad[:10]]
    outcomes = {r.outcome for r in results}
    assert outcomes == {"ok", "error"}  # the mutations both break files and leave some valid
    # the command kinds really ran their commands: signals both stopped and missed the command
    seen = F.summarize(results)["seen"]
    assert set(seen) == set(F.COMMAND_KINDS)
    exits = " ".join(seen["signal"])
    assert "exit 0" in exits and ("exit 130" in exits or "exit 143" in exits), seen["signal"]
    assert all("all exit 0" in k for k in seen["concurrent"]), seen["concurrent"]
    # a forked case inherits this (pytest) process's resident pages: judged on what it adds
    assert max(r.peak_rss for r in results) <= F.MEMORY_OK + F._rss_now()
