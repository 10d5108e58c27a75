"""Bad input, fuzzed at the library's boundary: every mutated scenario or instance is
either rejected (an InputError of one line naming the field, nothing written) or
accepted (complete output). That the CLI prints such an error as its one line with
exit 2 is tests/test_cli.py's."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from comparisons.experiments.fuzz import KINDS, fuzz_instance, fuzz_scenario
from covert_nmpc.config.scenario import preset_text
from covert_nmpc.model import PlanningInstance
from tests.support.factories import random_instance

SCENARIO = tomllib.loads(preset_text("paper-case3"))
INSTANCE = random_instance(np.random.default_rng(5), n_uavs=3, n_nodes=2).to_dict()
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.mark.parametrize("target", ["scenario", "instance"])
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(KINDS))
def test_fuzzed_inputs_never_crash(tmp_path, target, seed, kind):
    fuzz, base = (fuzz_scenario, SCENARIO) if target == "scenario" else (fuzz_instance, INSTANCE)
    outcome = fuzz(base, np.random.default_rng(seed), tmp_path / str(seed), kind)
    assert not outcome.crashed, f"{outcome.mutation.describe()}: {outcome.message}"
    assert outcome.rejected or outcome.accepted
    if outcome.rejected:
        assert outcome.names_field, f"{outcome.mutation.describe()}: {outcome.message}"
        assert "\n" not in outcome.message.strip()


@pytest.mark.parametrize("kind", ["nan", "inf", "wrong_type", "wrong_length"])
def test_each_kind_of_mutation_on_numeric_state_is_rejected(tmp_path, kind):
    data = json.loads(json.dumps(INSTANCE))
    value = data["uavs"][1]["state"]
    if kind == "nan":
        value[2] = float("nan")
    elif kind == "inf":
        value[2] = float("inf")
    elif kind == "wrong_type":
        value[2] = "high"
    else:
        value.pop()
    path = tmp_path / "i.json"
    path.write_text(json.dumps(data))
    with pytest.raises(Exception) as err:
        PlanningInstance.load(path)
    assert "uavs[1].state" in str(err.value)
