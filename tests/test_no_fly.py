"""No-fly zones, the constraint added as one spec module (docs/extending.md): margins by
hand, the instance and scenario formats, the feasibility check, the NLP's rows, and every
backend on a scenario with a zone on the UAVs' path, judged on the truth."""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.config.full_toml import scenario_to_full_toml
from covert_nmpc.config.scenario import parse_scenario, preset_text, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.feasibility import check_scenario
from covert_nmpc.model import Constraint, ControlGrid, ModelParams, PlanningInstance, ViolationWeights, constraint_margins, score_plan
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs.no_fly import CEILING_BAND
from covert_nmpc.model.zones import NoFlyZone
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcOptions, NmpcOrchestration, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.warm_start import initial_vector
from covert_nmpc.planners import PlannerContext, make_planner
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation
from tests.support.factories import hand_instance, paper_params, random_instance, stationary_nodes
from tree_search import solve_brute, solve_exact

NO_FLY = Constraint.NO_FLY
P = ModelParams()


def tracks_at(positions) -> np.ndarray:
    pos = np.asarray(positions, dtype=float)
    return np.concatenate([pos, np.zeros(pos.shape[:-1] + (2,))], axis=-1)


# -- margins by hand ---------------------------------------------------------------------

def test_margins_by_hand_with_ceiling_robust_radius_and_indices():
    """Zone 0: centre (0, 0), r = 50, ceiling 100; zone 1: centre (200, 0), r = 20, no
    ceiling. UAV 0 plans (D = 0), UAV 1 is estimated with D = 10."""
    zones = (NoFlyZone((0.0, 0.0), 50.0, 100.0), NoFlyZone((200.0, 0.0), 20.0))
    tracks = tracks_at(
        [
            [[300, 300, 150], [100, 0, 80], [30, 0, 80], [30, 0, 130]],  # outside; inside below the ceiling; above it
            [[300, 300, 150], [55, 0, 80], [190, 0, 500], [0, 0, 105]],  # robust radius 60 / 30, ceiling 110
        ]
    )
    inst = hand_instance(P, tracks[:, 0], stationary_nodes(P, [[0.0, 0.0]]), uav_margins=np.array([0.0, 10.0]), no_fly=zones)
    m = constraint_margins(tracks, inst)[NO_FLY]  # rows h Z + k
    expected = [
        [max(100 - 50, 80 - 100), max(30 - 50, 80 - 100), max(30 - 50, 130 - 100)],  # UAV 0, zone 0: 50, -20, 30
        [100 - 20, 170 - 20, 170 - 20],  # UAV 0, zone 1 (no ceiling): far
        [max(55 - 60, 80 - 110), max(190 - 60, 500 - 110), max(0 - 60, 105 - 110)],  # UAV 1, zone 0: -5, 390, -5
        [145 - 30, 10 - 30, 200 - 30],  # UAV 1, zone 1: 115, -20, 170
    ]
    np.testing.assert_allclose(m, expected, atol=1e-9)
    got = {(v.constraint, v.index): v.amount for v in score_plan_violations(inst, tracks)}
    assert got == {
        (NO_FLY, (0, 0, 2)): pytest.approx(20.0),
        (NO_FLY, (1, 0, 1)): pytest.approx(5.0),
        (NO_FLY, (1, 0, 3)): pytest.approx(5.0),
        (NO_FLY, (1, 1, 2)): pytest.approx(20.0),
    }
    # the fallback's weight of one metre inside a zone
    ok = constraint_margins(tracks, inst.replace(no_fly=())).total_violation()
    assert constraint_margins(tracks, inst).total_violation(ViolationWeights(no_fly_per_m=3.0)) == pytest.approx(ok + 3.0 * 50.0)
    # nominal: radius r for everybody
    nominal = constraint_margins(tracks, inst.nominal())[NO_FLY]
    assert nominal[2, 0] == pytest.approx(5.0) and nominal[2, 2] == pytest.approx(5.0)


def score_plan_violations(inst, tracks):
    return [v for v in constraint_margins(tracks, inst).violations() if v.constraint is NO_FLY]


def test_without_zones_nothing_changes():
    inst = random_instance(np.random.default_rng(0), 2, 2)
    grid = ControlGrid(inst.params)
    controls = grid.controls(np.zeros((2, inst.L), dtype=int))
    assert NO_FLY not in constraint_margins(plan_tracks(inst, controls), inst)


# -- formats -------------------------------------------------------------------------------

def test_instance_files_with_and_without_zones_load(tmp_path):
    inst = random_instance(np.random.default_rng(1), 2, 1)
    plain = inst.to_dict()
    assert "no_fly" not in plain  # files without zones stay as they were
    assert PlanningInstance.from_dict(plain).no_fly == ()
    zoned = inst.replace(no_fly=(NoFlyZone((10.0, -5.0), 30.0, 90.0), NoFlyZone((0.0, 0.0), 1.5)))
    zoned.save(tmp_path / "z.json")
    data = json.loads((tmp_path / "z.json").read_text())
    assert data["no_fly"] == [{"center": [10.0, -5.0], "radius": 30.0, "ceiling": 90.0}, {"center": [0.0, 0.0], "radius": 1.5}]
    assert PlanningInstance.load(tmp_path / "z.json").no_fly == zoned.no_fly


@pytest.mark.parametrize(
    "zone, field",
    [
        ({"center": [0.0, 0.0], "radius": 0.0}, "no_fly[0].radius"),
        ({"center": [0.0], "radius": 5.0}, "no_fly[0].center"),
        ({"radius": 5.0}, "no_fly[0].center"),
        ({"center": [0.0, 0.0], "radius": 5.0, "height": 3.0}, "no_fly[0].height"),
        ({"center": [0.0, float("nan")], "radius": 5.0}, "no_fly[0].center[1]"),
    ],
)
def test_bad_zones_name_the_field(zone, field):
    data = random_instance(np.random.default_rng(2), 1, 1).to_dict()
    data["no_fly"] = [zone]
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == field


ZONE_ON_PATH = "\n[[no_fly]]\ncenter = [100.0, -250.0]\nradius = 40.0\n"


def case1_with(extra: str, L: int = 2):
    return parse_scenario(preset_text("paper-case1").replace("L = 3", f"L = {L}") + extra)


def test_scenario_tables_round_trip_and_reach_the_instances():
    s = case1_with(ZONE_ON_PATH + "\n[[no_fly]]\ncenter = [0.0, 500.0]\nradius = 10.0\nceiling = 80.0\n")
    assert s.no_fly == (NoFlyZone((100.0, -250.0), 40.0), NoFlyZone((0.0, 500.0), 10.0, 80.0))
    assert parse_scenario(scenario_to_toml(s)).no_fly == s.no_fly
    assert parse_scenario(scenario_to_full_toml(s)).no_fly == s.no_fly  # covert-nmpc scenarios --full
    sim = Simulation(s.with_run(slots=1))
    log = sim.run()
    assert log.meta["no_fly"] == [z.to_dict() for z in s.no_fly]
    with pytest.raises(InputError) as err:
        case1_with("\n[[no_fly]]\ncenter = [0.0, 0.0]\nradius = -1.0\n")
    assert err.value.field == "no_fly[0].radius"


def test_a_uav_starting_inside_a_zone_is_refused():
    report = check_scenario(case1_with("\n[[no_fly]]\ncenter = [10.0, -190.0]\nradius = 20.0\n"))
    assert not report.feasible
    assert any("UAV 1 starts inside no-fly zone 0" in r for r in report.refusals)
    assert check_scenario(case1_with("\n[[no_fly]]\ncenter = [10.0, -190.0]\nradius = 20.0\nceiling = 140.0\n")).feasible  # it starts above
    assert check_scenario(case1_with(ZONE_ON_PATH)).feasible


# -- every backend, judged on the truth -----------------------------------------------------

BACKENDS = ("tree-paper", "tree-exact", "tree-brute", "nmpc", "hybrid")


def _flight(extra: str, backend: str, slots: int = 10):
    s = case1_with(extra).with_backend(backend).with_run(slots=slots)
    records = []
    log = Simulation(s).run(on_slot=records.append)
    return log, records


def _inside(log, centre, radius, ceiling=None):
    K = log.slots_done
    pos = log.uav_states[1 : K + 1, :, :3]
    inside = np.linalg.norm(pos[..., :2] - centre, axis=-1) < radius - 1e-6
    if ceiling is not None:
        inside &= pos[..., 2] < ceiling - 1e-6
    return int(inside.sum())


def test_the_zone_is_on_the_path():
    """Without the zone, the paper's method flies through it (so the test below means something)."""
    log, _ = _flight("", "tree-exact")
    assert _inside(log, (100.0, -250.0), 40.0) > 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_keeps_out_of_the_zone(backend):
    log, records = _flight(ZONE_ON_PATH, backend)
    assert _inside(log, (100.0, -250.0), 40.0) == 0  # by hand, on the truth
    assert compute_metrics(log).violations(NO_FLY) == 0  # the shared checker on the truth
    for rec in records:  # every plan the UAVs flew: honest about the zone
        for inst, result in zip(rec.instances, rec.results):
            assert inst.no_fly == (NoFlyZone((100.0, -250.0), 40.0),)
            margin = constraint_margins(plan_tracks(inst, result.controls), inst)[NO_FLY]
            if result.status.ok:
                assert margin.min() >= -1e-6


def test_the_random_baseline_is_judged_by_the_zone():
    """The baseline ignores the constraints by design (it flies into the zone); its plans
    are scored honestly against the zone, and the truth is judged (counted by hand)."""
    zone = "\n[[no_fly]]\ncenter = [80.0, -200.0]\nradius = 60.0\n"
    s = parse_scenario(preset_text("paper-case1") + zone).with_backend("random").with_run(slots=10)
    records = []
    log = Simulation(s).run(on_slot=records.append)
    assert compute_metrics(log).violations(NO_FLY) == _inside(log, (80.0, -200.0), 60.0) > 0
    entering = 0
    for rec in records:
        for inst, result in zip(rec.instances, rec.results):
            margin = constraint_margins(plan_tracks(inst, result.controls), inst)[NO_FLY]
            if margin.min() < -1e-9:
                entering += 1
                assert not result.status.ok and any(v.constraint is NO_FLY for v in score_plan(inst, result.controls).violations)
    assert entering > 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_over_a_low_zone_flying_is_allowed(backend):
    """A ceiling below the flight: the UAVs may pass over it, never through it."""
    log, _ = _flight(ZONE_ON_PATH + "ceiling = 120.0\n", backend)
    assert _inside(log, (100.0, -250.0), 40.0, 120.0) == 0
    assert compute_metrics(log).violations(NO_FLY) == 0
    if backend == "tree-exact":
        assert _inside(log, (100.0, -250.0), 40.0) > 0  # it does fly over


@pytest.mark.parametrize("seed", range(8))
def test_tree_exact_equals_enumeration_with_zones(seed):
    rng = np.random.default_rng(100 + seed)
    inst = random_instance(rng, 2, 1 + seed % 3, paper_params(L=2), robust=seed % 2 == 0)
    h = seed % 2
    ahead = inst.uav_states[h, :2] + 45.0 * np.array([np.cos(inst.uav_states[h, 4]), np.sin(inst.uav_states[h, 4])])
    zones = (NoFlyZone(tuple(ahead), 25.0, None if seed % 3 else float(inst.uav_states[h, 2]) + 5.0),)
    inst = inst.replace(no_fly=zones)
    exact, brute = solve_exact(inst), solve_brute(inst)
    assert exact.status == brute.status
    if exact.status.ok:
        np.testing.assert_array_equal(exact.sequences, brute.sequences)
        assert exact.objective == brute.objective
        assert score_plan(inst, exact.controls).feasible


# -- the NLP's rows ------------------------------------------------------------------------

@pytest.mark.parametrize("stagewise", [False, True], ids=["ipopt-layout", "stagewise"])
def test_nlp_rows_are_the_documented_smooth_rows_and_imply_the_margin(stagewise):
    rng = np.random.default_rng(7)
    inst = random_instance(rng, 2, 1, robust=True)
    centre = inst.uav_states[0, :2] + [40.0, 0.0]
    zones = (NoFlyZone(tuple(centre), 35.0, float(inst.uav_states[0, 2])), NoFlyZone((0.0, 0.0), 20.0))
    inst = inst.replace(no_fly=zones)
    problem = build_problem(ProblemShape.of(inst), NmpcOptions(), stagewise)
    g = ca.Function("g", [problem.w, problem.p], [problem.g])
    grid = ControlGrid(inst.params)
    implied = 0
    for _ in range(30):
        controls = rng.uniform(grid.lower, grid.upper, size=(2, inst.L, 3))
        rows = np.asarray(g(initial_vector(problem.variables, inst, controls), problem.parameters.pack(instance_values(inst, False)))).ravel()
        tracks = plan_tracks(inst, controls)
        margins = constraint_margins(tracks, inst)[NO_FLY]  # (N Z, L)
        at = 0
        for grp in problem.groups:
            if grp.kind is NO_FLY:
                l = grp.l
                got = rows[at : at + grp.size]
                for h in range(2):
                    for k, z in enumerate(zones):
                        R = z.radius + inst.uav_margins[h]
                        p = tracks[h, l, :3]
                        rho2 = float(np.sum((p[:2] - z.center) ** 2))
                        t = 0.0 if z.ceiling is None else min(max((p[2] - (z.ceiling + inst.uav_margins[h])) / CEILING_BAND, 0.0), 1.0)
                        want = (rho2 - R**2 * (1 - t * t * (3 - 2 * t))) / max(R, 1.0) ** 2
                        assert got[h * 2 + k] == pytest.approx(want, rel=1e-9, abs=1e-9)
                        if got[h * 2 + k] >= 0:  # the row implies the constraint (never too lax)
                            implied += 1
                            assert margins[h * 2 + k, l - 1] >= -1e-9
            at += grp.size
    assert implied > 0


def test_nmpc_plan_keeps_out_on_an_instance_with_a_zone_ahead():
    inst = random_instance(np.random.default_rng(3), 2, 2)
    h = 0
    ahead = inst.uav_states[h, :2] + 50.0 * np.array([np.cos(inst.uav_states[h, 4]), np.sin(inst.uav_states[h, 4])])
    inst = inst.replace(no_fly=(NoFlyZone(tuple(ahead), 30.0),))
    result = make_planner("nmpc", PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None))).plan(inst)
    margins = constraint_margins(plan_tracks(inst, result.controls), inst)[NO_FLY]
    if result.status.ok:
        assert margins.min() >= -1e-6
    else:
        assert result.fallback
