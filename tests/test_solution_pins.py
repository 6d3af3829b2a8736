"""Every filter variant gives the solution it gave when the pins were written (tests/solution_pins.py):
bit for bit on the CPU that wrote them, to 1e-9 relative in every dataset's sum on another one (numba
compiles for the host, so another instruction set may round differently)."""

from __future__ import annotations

import json
import math

import pytest

from tests.solution_pins import PINS, VARIANTS, cpu_signature, fingerprint, run_variant, sample_trial

PINNED = json.loads(PINS.read_text())


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    return sample_trial(tmp_path_factory.mktemp("pins"))


@pytest.mark.parametrize("kind,coupling,states", VARIANTS, ids=[f"{k}-{c}-{s}" for k, c, s in VARIANTS])
def test_solution_equals_its_pin(trial, tmp_path, kind, coupling, states):
    name = f"{kind}-{coupling}-{states}"
    got = fingerprint(run_variant(trial, kind, coupling, states, tmp_path / name))
    want = PINNED["variants"][name]
    assert sorted(got["hashes"]) == sorted(want["hashes"]), "solution.h5 datasets differ"
    if PINNED["cpu"] == cpu_signature():
        differ = [k for k, h in want["hashes"].items() if got["hashes"][k] != h]
        assert not differ, f"{name}: not bit-identical: {differ}"
    else:
        differ = [k for k, s in want["sums"].items()
                  if not math.isclose(got["sums"][k], s, rel_tol=1e-9, abs_tol=1e-9)]
        assert not differ, f"{name}: sums differ beyond 1e-9 on this CPU: {differ}"
