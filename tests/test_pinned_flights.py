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
(kept in the file); with other versions the test is skipped with the reason.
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


def _libraries() -> dict[str, str]:
    return {name: version(name) for name in LIBRARIES}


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
        pytest.skip(f"pins recorded with {pins['libraries']}, running {_libraries()}: regenerate with COVERT_REGEN_PINS=1")
    assert key in pins["flights"], f"no pin for {key}: regenerate with COVERT_REGEN_PINS=1"
    assert got == pins["flights"][key], f"{key} flies differently from its pin (a behaviour change: on purpose? then regenerate)"
