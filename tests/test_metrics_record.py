"""The typed metrics record: round trips of stored metrics.json files, older files,
spec-driven counts, and the inverted-flight time on hand-made logs.

``tests/data/runs/*`` are run directories (log.npz, metrics.json) of the same flight,
written by earlier versions of the project: paper-case1 with tree-paper, 10 slots, and
UAV 1's solver raising in slots 2-4 (``[[faults]] kind = "solver_error"``):

* ``before_flight_path``: written before theta_max and no-fly zones were judged in flight
  (no ``flight_path_violations``, no ``no_fly_violations``, other key order);
* ``specs``: written by the version that judged every constraint through the specs, the
  last before the typed record.
"""

from __future__ import annotations

import json
import pickle
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.model.specs import AVG_DISTANCE, FLIGHT_PATH, NO_FLY, SNR, Judged, Scope, registry
from covert_nmpc.model.specs.altitude import Altitude
from covert_nmpc.planners import PlanStatus
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import compute_metrics, time_beyond
from covert_nmpc.sim.metrics_record import FrozenMap, RunMetrics, in_flight
from covert_nmpc.sim.simulator import Simulation

RUNS = Path(__file__).parent / "data" / "runs"
#: keys the record adds to a metrics.json of the versions above (run level, per UAV)
NEW_KEYS = {"given_up_slots", "horizon", "truth_causes", "window_slots", "inverted_flight_s", "flight_time_s", "inverted_flight_share"}
NEW_UAV_KEYS = {"given_up_slots", "inverted_flight_s", "flight_time_s", "inverted_flight_share"}
JUDGED_SINCE = {"flight_path_violations", "no_fly_violations"}
#: judged since both versions (the operating areas and the sensing constraint)
AREAS_SINCE = {"keep_in_violations", "sensing_range_violations"}


def _stored(name: str) -> tuple[str, dict]:
    text = (RUNS / name / "metrics.json").read_text()
    return text, json.loads(text)


@pytest.mark.parametrize("name", ["before_flight_path", "specs"])
def test_the_record_round_trips_a_stored_metrics_json(name):
    text, data = _stored(name)
    record = RunMetrics.from_dict(data)
    assert record.to_dict() == data
    if name == "specs":  # the same file, byte for byte, key order included
        assert json.dumps(record.to_dict(), indent=1) == text
    assert record.scenario == "paper-case1" and record.backend == "tree-paper" and record.slots == 10
    assert record.plans.status[PlanStatus.FAILED] == 3 and record.plans.infeasible == 5 and record.plans.fallback == 5
    assert record.uav_slots == 20 and record.fallback_share == 0.25
    assert record.first_messages[PlanStatus.FAILED].slot == 2 and record.first_messages[PlanStatus.FAILED].uav_name == "UAV1"
    assert record.per_uav[1].truth[AVG_DISTANCE].min_margin == data["per_uav"][1]["avg_distance_min_margin_m"]
    assert pickle.loads(pickle.dumps(record)) == record  # a sweep sends records between processes


def test_keys_an_older_version_did_not_write_are_none_and_stay_out():
    _, data = _stored("before_flight_path")
    record = RunMetrics.from_dict(data)
    assert record.violations(FLIGHT_PATH) is None and record.violations(NO_FLY) is None  # not judged then
    assert record.violations(SNR) == 0 and record.per_uav[0].truth[FLIGHT_PATH].violations is None
    assert record.inverted is None and record.window_slots is None and record.plans.given_up is None and record.causes is None
    out = record.to_dict()
    assert not (JUDGED_SINCE | NEW_KEYS) & set(out) and not (JUDGED_SINCE | NEW_UAV_KEYS) & set(out["per_uav"][0])


def _to_the_last_bits(value):
    """``value`` with every float made ``pytest.approx`` at a relative 1e-12 (ints, strings and None exact)."""
    if isinstance(value, dict):
        return {k: _to_the_last_bits(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_to_the_last_bits(v) for v in value]
    if isinstance(value, float):
        return pytest.approx(value, rel=1e-12, abs=0.0, nan_ok=True)
    return value


@pytest.mark.parametrize("name", ["before_flight_path", "specs"])
def test_todays_metrics_of_a_stored_log_keep_every_stored_value(name):
    """The metrics computed now from the stored log: every key the older version wrote
    has its value, and the keys added since are exactly the documented ones."""
    _, old = _stored(name)
    new = compute_metrics(SimLog.load(RUNS / name / "log.npz")).to_dict()
    added = (JUDGED_SINCE if name == "before_flight_path" else set()) | AREAS_SINCE
    assert set(new) - set(old) == NEW_KEYS | added and not set(old) - set(new)
    # equal to the last bits but for sums of floats, which numpy's SIMD kernels of
    # another CPU (AVX-512 against AVX2) may round differently
    assert {k: new[k] for k in old if k != "per_uav"} == _to_the_last_bits({k: v for k, v in old.items() if k != "per_uav"})
    for u_new, u_old in zip(new["per_uav"], old["per_uav"], strict=True):
        assert set(u_new) - set(u_old) == NEW_UAV_KEYS | added
        assert {k: u_new[k] for k in u_old} == _to_the_last_bits(u_old)
    assert new["window_slots"] == 3 and all(new[k] == 0 for k in added)


def test_a_file_that_is_not_a_runs_metrics_names_the_missing_key():
    _, data = _stored("specs")
    del data["per_uav"][0]["solve_time"]
    with pytest.raises(InputError, match=r"^runs/x/metrics.json: missing key 'solve_time'"):
        RunMetrics.from_dict(data, "runs/x/metrics.json")
    with pytest.raises(InputError, match="not the metrics.json of a run"):
        RunMetrics.from_dict({**_stored("specs")[1], "status_counts": {}, "per_uav": [{**data["per_uav"][1], "status_counts": {"lost": 1}}]})


class _Ceiling(Altitude):
    """A constraint registered by a plug-in: 'z below 120 m', with its own metric."""

    name = "ceiling_test"
    metric = "ceiling_test_violations"
    metric_label = "ceiling entries"

    def state_margins(self, states, owner, instance):
        return (120.0 - states[..., 2])[..., None]


def test_a_new_spec_brings_its_count_into_the_record_and_the_file(monkeypatch):
    """The record is driven by the registered specs: a new one is counted, read and
    written under its own metric key with no edit of the record."""
    spec = _Ceiling()
    monkeypatch.setattr(registry, "CONSTRAINTS", registry.CONSTRAINTS + (spec,))
    assert in_flight()[-1] is spec and in_flight(Scope.PER_UAV)[-1] is spec and spec.judged is Judged.INSTANT
    log = Simulation(load_scenario("paper-case1").with_backend("random").with_run(slots=4)).run()
    m = compute_metrics(log)
    above = log.uav_states[1:5, :, 2] > 120.0  # (instant, UAV) pairs above the ceiling, by hand
    assert above.any() and m.violations(spec) == int(above.sum())
    assert [u.truth[spec].violations for u in m.per_uav] == [int(v) for v in above.sum(axis=0)]
    d = m.to_dict()
    assert d["ceiling_test_violations"] == int(above.sum()) and "ceiling_test_violations" in d["per_uav"][0]
    assert RunMetrics.from_dict(d) == m
    monkeypatch.setattr(registry, "CONSTRAINTS", registry.CONSTRAINTS[:-1])
    between = {k: v for k, v in d["truth_causes"]["between_instants_by_constraint"].items() if k != "ceiling_test_violations"}
    assert RunMetrics.from_dict(d).to_dict() == {k: v for k, v in d.items() if k != "ceiling_test_violations"} | {
        "per_uav": [{k: v for k, v in u.items() if k != "ceiling_test_violations"} for u in d["per_uav"]],
        "truth_causes": d["truth_causes"] | {"between_instants_by_constraint": between},
    }


def test_time_beyond_the_vertical_within_a_slot_against_sampling():
    """theta is linear over a slot: the exact time with abs(theta) > pi/2, against a
    fine sampling of the slot (an independent reference)."""
    theta0 = np.array([0.0, 2.0, 2.0, -3.0, 1.0, np.pi / 2, 7.0, -0.5])
    theta1 = np.array([2.0, 2.0, -2.0, 3.0, 1.2, np.pi / 2, 4.0, -0.4])
    s = (np.arange(200_000) + 0.5) / 200_000
    sampled = np.mean(np.abs(theta0[:, None] + (theta1 - theta0)[:, None] * s) > np.pi / 2, axis=1) * 2.0
    got = time_beyond(theta0, theta1, 2.0)
    np.testing.assert_allclose(got, sampled, atol=1e-4)
    assert got[1] == 2.0 and got[4] == 0.0 and got[5] == 0.0 and got[6] == 2.0  # constant and boundary cases
    assert got[0] == pytest.approx(2.0 * (2.0 - np.pi / 2) / 2.0)


def test_inverted_flight_of_a_hand_made_log():
    """Hand-set theta tracks: UAV 1 climbs from 0 to 2 rad in slot 0 and stays at 2 rad;
    UAV 2 flies level and is gone from instant 2 on. Seconds and shares by hand (tau = 1 s)."""
    log = Simulation(load_scenario("paper-case2").with_backend("random").with_run(slots=3)).run()
    log.uav_states[:, 0, 3] = [0.0, 2.0, 2.0, 2.0]
    log.uav_states[:, 1, 3] = [0.0, 0.0, 0.0, 0.0]
    log.uav_states[3, 1, 3] = 3.0  # after it left: not flown, not counted
    log.alive[2:, 1] = False
    m = compute_metrics(log)
    first = (2.0 - np.pi / 2) / 2.0  # part of slot 0 past pi/2
    u1, u2 = (u.inverted for u in m.per_uav)
    assert (u1.seconds, u1.flight_s) == (pytest.approx(first + 2.0), 3.0) and u1.share == pytest.approx((first + 2.0) / 3.0)
    assert (u2.seconds, u2.flight_s) == (0.0, 1.0)  # slot 0 only: alive at both ends
    assert m.inverted.seconds == pytest.approx(first + 2.0) and m.inverted.flight_s == 4.0
    d = m.to_dict()
    assert d["inverted_flight_share"] == pytest.approx((first + 2.0) / 4.0)
    assert d["per_uav"][0]["inverted_flight_s"] == pytest.approx(first + 2.0)


def test_the_layers_given_up_is_summed_written_read_and_shown(capsys):
    """Per-UAV counts by layer (the log's ``given_up``), summed over the team, in
    metrics.json as ``given_up_slots``, in the summary."""
    from covert_nmpc.cli import _print_run_summary

    stored = RunMetrics.from_dict(_stored("specs")[1])
    layers = [FrozenMap.of({"safety": 1, "surveillance": 2}), FrozenMap.of({"surveillance": 1, "average_distance": 3})]
    m = replace(stored, per_uav=tuple(replace(u, plans=replace(u.plans, given_up=g)) for u, g in zip(stored.per_uav, layers)))
    assert dict(m.plans.given_up) == {"safety": 1, "surveillance": 3, "average_distance": 3}
    d = m.to_dict()
    assert d["given_up_slots"] == {"safety": 1, "surveillance": 3, "average_distance": 3}
    assert d["per_uav"][1]["given_up_slots"] == {"surveillance": 1, "average_distance": 3}
    assert RunMetrics.from_dict(d) == m and "given_up_slots" not in stored.to_dict()
    _print_run_summary(SimpleNamespace(out_dir="runs/x", metrics=m))
    lines = capsys.readouterr().out.splitlines()
    plans = lines.index(next(line for line in lines if line.startswith("plans of")))
    assert lines[plans] == "plans of 20 UAV-slots: 0 optimal, 15 feasible, 2 infeasible, 3 failed; fallback flown in 5 (25.0 %)"
    assert lines[plans + 1] == "layer given up (docs/model.md section 7): 1 safety, 3 surveillance, 3 average distance"
