"""The preset closed loops, pinned: every backend's 90-slot flight of every paper case.

Guards refactors that must not change behaviour (with the default budgets, which bound a
plan's work by iterations, starts and samples and not by wall time, so that no flight
depends on the load of the machine): the hash covers every array a run
decides (true states, commands, estimates, margins, plans, sequences, statuses,
objectives, fallback flags, violations), not the wall-clock solve times, the plans'
messages or the log's meta (which quotes the scenario text). A change that alters a rule
on purpose regenerates the pins and says so in its commit:

    COVERT_REGEN_PINS=1 python -m pytest tests/test_pinned_flights.py

The pins are bit-level, so they hold for the library versions they were recorded with
(kept in the file); with other versions the test is skipped with the reason, unless
``COVERT_REQUIRE_PINS`` is set (as ``.ci/run`` does, installing the versions of
``.ci/constraints.txt``): then it fails. The lock and the pins' record must agree. The
record also holds numpy's run-time SIMD kernels (none: ``.ci/run`` sets
``NPY_DISABLE_CPU_FEATURES``), since AVX2 and AVX-512 kernels differ in the last bits.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import fields
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.simulator import Simulation

PIN_FILE = Path(__file__).parent / "data" / "pinned_flights.json"
LOCK_FILE = Path(__file__).parent.parent / ".ci" / "constraints.txt"
CASES = ("paper-case1", "paper-case2", "paper-case3")
BACKENDS = ("tree-paper", "tree-exact", "nmpc", "hybrid", "random")
#: Arrays of a log that are not decisions of the run.
NOT_DECIDED = ("meta", "solve_time", "message")
LIBRARIES = ("numpy", "scipy", "casadi")


def flight_hash(log: SimLog) -> str:
    digest = hashlib.sha256()
    for f in fields(log):
        if f.name in NOT_DECIDED:
            continue
        array = np.ascontiguousarray(getattr(log, f.name))
        digest.update(f.name.encode() + str(array.dtype).encode() + str(array.shape).encode() + array.tobytes())
    return digest.hexdigest()


#: What .ci/run sets so that numpy runs its baseline kernels only: the SIMD kernels it
#: dispatches at run time (AVX2, AVX-512) round sin, cos and sums differently in the last
#: bits, so a flight pinned on one CPU flies differently, bit for bit, on another.
BASELINE_SIMD = "NPY_DISABLE_CPU_FEATURES='X86_V3 X86_V4 AVX512_ICL AVX512_SPR'"


def numpy_simd() -> list[str]:
    """The SIMD extensions numpy dispatches to in this process (beyond its baseline)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return sorted(name for name in __cpu_dispatch__ if __cpu_features__.get(name))


def _libraries() -> dict:
    return {**{name: version(name) for name in LIBRARIES}, "numpy_simd": numpy_simd()}


def _pins() -> dict:
    return json.loads(PIN_FILE.read_text()) if PIN_FILE.exists() else {"libraries": _libraries(), "flights": {}}


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("backend", BACKENDS)
def test_preset_flight_is_pinned(case, backend):
    pins = _pins()
    key = f"{case}/{backend}"
    log = Simulation(load_scenario(case).with_backend(backend)).run()
    assert log.complete and log.slots_done == 90
    got = flight_hash(log)
    if os.environ.get("COVERT_REGEN_PINS"):
        pins["libraries"] = _libraries()
        pins["flights"][key] = got
        PIN_FILE.write_text(json.dumps(pins, indent=1, sort_keys=True) + "\n")
        return
    if pins["libraries"] != _libraries():
        if os.environ.get("COVERT_REQUIRE_PINS"):
            pytest.fail(f"pins recorded with {pins['libraries']}, running {_libraries()} although COVERT_REQUIRE_PINS is set")
        pytest.skip(
            f"pins recorded with {pins['libraries']}, running {_libraries()}: install .ci/constraints.txt's versions "
            f"and run with {BASELINE_SIMD}, or regenerate with COVERT_REGEN_PINS=1"
        )
    assert key in pins["flights"], f"no pin for {key}: regenerate with COVERT_REGEN_PINS=1"
    assert got == pins["flights"][key], f"{key} flies differently from its pin (a behaviour change: on purpose? then regenerate)"


def locked_versions(text: str) -> dict[str, str]:
    """``name==version`` lines of a constraints file (comments and blanks skipped), names lower-cased."""
    out = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, ver = line.partition("==")
            assert sep, f"constraints line without ==: {line!r}"
            out[name.strip().lower().replace("_", "-")] = ver.strip()
    return out


def test_the_ci_lock_holds_the_versions_the_pins_were_recorded_with():
    locked = locked_versions(LOCK_FILE.read_text())
    recorded = _pins()["libraries"]
    assert {name: locked.get(name) for name in LIBRARIES} == {name: recorded[name] for name in LIBRARIES}


def test_ci_runs_numpy_on_the_baseline_kernels_the_pins_were_recorded_with():
    ci = (Path(__file__).parent.parent / ".ci" / "run").read_text()
    assert f"export {BASELINE_SIMD}" in ci and _pins()["libraries"]["numpy_simd"] == []
