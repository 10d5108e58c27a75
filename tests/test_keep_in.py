"""Operating areas ([[keep_in]]), a SAFETY-layer constraint spec, and the turning-disc
terminal set: the polygon geometry by hand (a concave polygon), the deficiency-tree
formula against the exact signed distance, input errors, margins and the union, the
formats, the feasibility check, the truth, tree-exact against enumeration, the NLP's rows,
and every backend on a scenario whose area the UAVs would leave."""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.config.full_toml import scenario_to_full_toml
from covert_nmpc.config.scenario import parse_scenario, preset_text, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.feasibility import check_scenario
from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance, ViolationWeights, constraint_margins, score_plan
from covert_nmpc.model.formulation import TerminalSet
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.polygon import formula, formula_value, signed_distance
from covert_nmpc.model.specs import KEEP_IN, TERMINAL_KEEP_IN
from covert_nmpc.model.specs.keep_in import SMOOTH_WIDTH, turn_radius
from covert_nmpc.model.zones import KeepInArea
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.warm_start import initial_vector
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation
from covert_nmpc.sim.truth import truth
from tests.support.factories import hand_instance, paper_params, random_instance, stationary_nodes
from tree_search import solve_brute, solve_exact

#: An L: the square [0, 200]^2 without its top right quarter (concave at (100, 100)).
L_SHAPE = np.array([[0, 0], [200, 0], [200, 100], [100, 100], [100, 200], [0, 200]], dtype=float)
P = ModelParams()


def states_at(xy, z=150.0, psi=0.0) -> np.ndarray:
    xy = np.asarray(xy, dtype=float)
    return np.concatenate([xy, np.full(xy.shape[:-1] + (1,), z), np.zeros(xy.shape[:-1] + (1,)), np.full(xy.shape[:-1] + (1,), psi)], axis=-1)


# -- geometry by hand ------------------------------------------------------------------------

def test_signed_distance_of_a_concave_polygon_by_hand():
    points = [[50, 50], [150, 50], [90, 90], [150, 150], [110, 110], [-30, 240], [100, 150], [250, 50]]
    want = [50.0, 50.0, math.sqrt(200.0), -50.0, -10.0, -50.0, 0.0, -50.0]
    np.testing.assert_allclose(signed_distance(np.array(points, dtype=float), L_SHAPE), want, atol=1e-12)
    # point in polygon: the notch is inside the hull but outside the polygon, in either orientation
    assert signed_distance(np.array([150.0, 150.0]), L_SHAPE[::-1]) == pytest.approx(-50.0)


def test_the_deficiency_tree_of_the_l_by_hand():
    f = formula(L_SHAPE)
    assert f.structure == (5, ((3, ()),))  # the hull (5 edges) less the notch (a triangle)
    # at (90, 90): the hull's nearest halfplanes give 84.85 (x + y <= 300), 90, 90; the notch's
    # triangle min(y - 100, x - 100, ...) = -10, negated 10: f = 10 < sd = 14.14
    assert formula_value(np.array([90.0, 90.0]), f) == pytest.approx(10.0, abs=1e-12)
    # at (130, 130), in the notch: the notch's triangle gives min(30, 30, (300 - 260) / sqrt 2),
    # negated -28.28, above the hull's 28.28: f = -28.28 > sd = -30
    assert formula_value(np.array([130.0, 130.0]), f) == pytest.approx(-40.0 / math.sqrt(2.0), abs=1e-12)
    assert signed_distance(np.array([130.0, 130.0]), L_SHAPE) == pytest.approx(-30.0)


@pytest.mark.parametrize(
    "vertices",
    [
        L_SHAPE,
        np.array([[0, 0], [10, 0], [10, 10], [2, 10], [2, 4], [6, 4], [6, 6], [4, 6], [4, 8], [8, 8], [8, 2], [0, 2]], dtype=float) * 30,
        np.array([[0, 0], [300, 0], [300, 300], [150, 120], [0, 300]], dtype=float),  # a V with collinear hull points
        np.array([[0, 0], [100, 0], [200, 0], [200, 200], [0, 200]], dtype=float),
        np.array([[0, 0], [400, 0], [400, 400], [300, 400], [200, 300], [0, 400]], dtype=float),  # the chain runs along the lid, then dips
    ],
    ids=["L", "spiral", "V", "collinear", "along-the-lid"],
)
def test_formula_has_the_sign_and_bounds_the_distance_and_the_smooth_row_bounds_it(vertices):
    rng = np.random.default_rng(0)
    lo, hi = vertices.min(axis=0) - 60, vertices.max(axis=0) + 60
    pts = rng.uniform(lo, hi, size=(20000, 2))
    sd = signed_distance(pts, vertices)
    f = formula(vertices)
    fv = formula_value(pts, f)
    smooth = formula_value(pts, f, SMOOTH_WIDTH)
    away = np.abs(sd) > 1e-9
    np.testing.assert_array_equal(np.sign(fv[away]), np.sign(sd[away]))
    assert np.all(np.abs(fv) <= np.abs(sd) + 1e-9)
    assert np.all(smooth <= fv + 1e-9)  # the NLP's row never lets a point through that f refuses
    assert np.any(fv > 0) and np.any(fv < 0)


@pytest.mark.parametrize(
    "points, message",
    [
        ([[0, 0], [100, 0]], "need 3..64 corners"),
        ([[0, 0], [100, 100], [100, 0], [0, 100]], "not a simple polygon: edge 0"),
        ([[0, 0], [100, 0], [100, 100], [0, 0]], "distinct"),
        ([[0, 0], [50, 50], [100, 100]], "not a simple polygon"),
        ([[0, 0], [100, 0], [0, float("nan")]], "finite"),
    ],
)
def test_bad_areas_name_the_field(points, message):
    text = preset_text("paper-case1") + f"\n[[keep_in]]\npoints = [[-1000.0, -1000.0], [1000.0, -1000.0], [0.0, 1000.0]]\n\n[[keep_in]]\npoints = {json.dumps(points).replace('NaN', 'nan')}\n"
    with pytest.raises(InputError) as err:
        parse_scenario(text)
    assert err.value.field.startswith("keep_in[1].points") and message in err.value.message, str(err.value)


# -- margins, union, robust ------------------------------------------------------------------

def test_margins_by_hand_over_a_union_robust():
    """Areas: the L and the square [300, 500] x [0, 200]. UAV 0 plans (D = 0), UAV 1 is
    estimated with D = 20."""
    areas = (KeepInArea(tuple(map(tuple, L_SHAPE))), KeepInArea(((300.0, 0.0), (500.0, 0.0), (500.0, 200.0), (300.0, 200.0))))
    tracks = states_at(
        [
            [[50, 50], [90, 90], [150, 150], [400, 100]],  # in L; the concave corner; the notch; in the square
            [[50, 50], [50, 50], [250, 100], [310, 100]],  # 50 - 20; between (-50 from both) - 20; 10 - 20
        ]
    )
    inst = hand_instance(P, tracks[:, 0], stationary_nodes(P, [[0.0, 0.0]]), uav_margins=np.array([0.0, 20.0]), keep_in=areas)
    m = constraint_margins(tracks, inst)[KEEP_IN]
    np.testing.assert_allclose(m, [[math.sqrt(200.0), -50.0, 100.0], [30.0, -70.0, -10.0]], atol=1e-9)
    got = {v.index: v.amount for v in constraint_margins(tracks, inst).violations() if v.constraint is KEEP_IN}
    assert got == {(0, 2): pytest.approx(50.0), (1, 2): pytest.approx(70.0), (1, 3): pytest.approx(10.0)}
    ok = constraint_margins(tracks, inst.replace(keep_in=())).total_violation()
    weighted = constraint_margins(tracks, inst).total_violation(ViolationWeights(keep_in_per_m=2.0))
    assert weighted == pytest.approx(ok + 2.0 * 130.0)
    assert constraint_margins(tracks, inst.nominal())[KEEP_IN][1, 0] == pytest.approx(50.0)


def test_terminal_keep_in_by_hand():
    """The square [-1000, 1000]^2, heading +x, R = v_min^2 / (g tan Phi_max): 167.9 m at
    30 m/s (n_v = 1), 41.98 m at 15 m/s (n_v = 2); a climbing state leaves room for the
    levelling slot, v_min tau (1 - cos theta)."""
    R = turn_radius(P)
    assert R == pytest.approx(30.0**2 / (9.81 * math.tan(0.5))) and R == pytest.approx(167.9, abs=0.05)
    square = (KeepInArea(((-1000.0, -1000.0), (1000.0, -1000.0), (1000.0, 1000.0), (-1000.0, 1000.0))),)

    def margin(params, xy, theta=0.0):
        tracks = np.repeat(states_at([xy])[:, None], params.L + 1, axis=1)  # (1, L+1, 5)
        tracks[..., 3] = theta
        inst = hand_instance(params, tracks[:, 0], stationary_nodes(params, [[0.0, 0.0]]), keep_in=square, terminal=TerminalSet.LEVEL_OFF)
        return float(constraint_margins(tracks, inst)[TERMINAL_KEEP_IN][0, 0])

    # (0, 500): the right disc's centre (0, 500 - R) is 500 + R from the top: 500; (0, 900):
    # right centre 100 + R inside: 100; (900, 0): both centres 100 from the wall x = 1000: 100 - R
    got = [margin(P, xy) for xy in ([0.0, 500.0], [0.0, 900.0], [900.0, 0.0])]
    np.testing.assert_allclose(got, [500.0, 100.0, 100.0 - R], atol=1e-9)
    slow = ModelParams(n_v=2, theta_max=0.35)
    r = turn_radius(slow)
    assert r == pytest.approx(15.0**2 / (9.81 * math.tan(0.5))) and r == pytest.approx(41.98, abs=0.01)
    assert margin(slow, [900.0, 0.0]) == pytest.approx(100.0 - r)
    assert margin(slow, [900.0, 0.0], 0.3) == pytest.approx(100.0 - r - 15.0 * (1 - math.cos(0.3)))


# -- formats, feasibility, truth ---------------------------------------------------------------

AREA = """
[[keep_in]]
points = [[-150.0, -260.0], [150.0, -260.0], [150.0, -120.0], [40.0, -120.0], [40.0, 120.0], [150.0, 120.0], [150.0, 260.0], [-150.0, 260.0]]
"""
AREA_POINTS = ((-150.0, -260.0), (150.0, -260.0), (150.0, -120.0), (40.0, -120.0), (40.0, 120.0), (150.0, 120.0), (150.0, 260.0), (-150.0, 260.0))


def case1_with(extra: str, L: int = 2, planner: str = ""):
    return parse_scenario(preset_text("paper-case1").replace("L = 3", f"L = {L}").replace("[planner]\n", "[planner]\n" + planner) + extra)


def test_instance_files_with_and_without_areas_load(tmp_path):
    inst = random_instance(np.random.default_rng(1), 2, 1)
    assert "keep_in" not in inst.to_dict() and PlanningInstance.from_dict(inst.to_dict()).keep_in == ()
    area = inst.replace(keep_in=(KeepInArea(AREA_POINTS),))
    area.save(tmp_path / "a.json")
    data = json.loads((tmp_path / "a.json").read_text())
    assert data["keep_in"] == [{"points": [list(p) for p in AREA_POINTS]}]
    assert PlanningInstance.load(tmp_path / "a.json").keep_in == area.keep_in
    data["keep_in"] = [{"points": [[0, 0], [1, 1]]}]
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == "keep_in[0].points"


def test_scenario_tables_round_trip_reach_the_instances_and_leave_the_presets_alone():
    s = case1_with(AREA)
    assert s.keep_in == (KeepInArea(AREA_POINTS),)
    assert parse_scenario(scenario_to_toml(s)).keep_in == s.keep_in
    assert parse_scenario(scenario_to_full_toml(s)).keep_in == s.keep_in
    records = []
    log = Simulation(s.with_run(slots=1)).run(on_slot=records.append)
    assert log.meta["keep_in"] == [{"points": [list(p) for p in AREA_POINTS]}]
    assert all(inst.keep_in == s.keep_in for inst in records[0].instances)
    # unset keys leave every preset's resolved text (its hash) as it was (the fixed-wing
    # presets set a camera's sensing_range, docs/scenarios.md)
    for name in ("paper-case1", "paper-case2", "paper-case3", "fixed-wing-case1"):
        text = scenario_to_toml(parse_scenario(preset_text(name)))
        for key in ("keep_in", "notice_range", "keep_in_per_m", "sensing_range_per_m") + (("sensing_range",) if name.startswith("paper") else ()):
            assert key not in text, (name, key)


def test_a_uav_starting_outside_every_area_is_refused():
    report = check_scenario(case1_with("\n[[keep_in]]\npoints = [[-100.0, -100.0], [100.0, -100.0], [100.0, 300.0], [-100.0, 300.0]]\n"))
    assert not report.feasible
    assert any("UAV 1 starts at (0, -200) m (uavs[0].state), 100.0 m outside every operating area" in r for r in report.refusals)
    assert check_scenario(case1_with(AREA)).feasible


def test_the_truth_counts_a_uav_that_leaves():
    """Three instants after the start; UAV 1 is outside the L at instants 2 and 3, UAV 2 never."""
    states = states_at([[[50, 50], [50, 150]], [[90, 90], [60, 150]], [[150, 150], [70, 150]], [[110, 110], [80, 150]]])  # (T, n, 5)
    nodes = np.zeros((4, 1, 3))
    t = truth(P, states, nodes, np.ones((4, 1)), np.array([100.0, 100.0]), keep_in=(KeepInArea(tuple(map(tuple, L_SHAPE))),))
    m = t.margins()[KEEP_IN]
    np.testing.assert_allclose(m[0], [math.sqrt(200.0), -50.0, -10.0], atol=1e-9)
    assert int(np.sum(m < -1e-9)) == 2


# -- tree-exact = enumeration; NLP rows --------------------------------------------------------

def _wall_before(inst, h, track_xy: np.ndarray, wall: float | None = None, half: float = 300.0) -> tuple[KeepInArea, ...]:
    """A concave area (a box of half width ``half`` with a notch at its back) whose front
    wall crosses UAV h's track ``(L+1, 2)`` at 60 % of the way to its end (or ``wall`` m
    ahead), and a small box around the other UAV."""
    start, end = track_xy[0], track_xy[-1]
    fwd = (end - start) / max(np.linalg.norm(end - start), 1e-9)
    left = np.array([-fwd[1], fwd[0]])
    w = 0.6 * float(np.linalg.norm(end - start)) if wall is None else wall
    local = [(-400, -half), (w, -half), (w, half), (-400, half), (-400, 100), (-200, 100), (-200, -100), (-400, -100)]
    pts = tuple(tuple(start + a * fwd + b * left) for a, b in local)
    other = inst.uav_states[1 - h, :2]
    r = min(100.0, 0.3 * float(np.linalg.norm(other - start)))  # a box that does not reach UAV h
    box = ((other[0] - r, other[1] - r), (other[0] + r, other[1] - r), (other[0] + r, other[1] + r), (other[0] - r, other[1] + r))
    return (KeepInArea(pts), KeepInArea(box))


def _exact_against_brute(seed: int) -> bool:
    """tree-exact against enumeration on an instance whose area cuts the unconstrained
    optimum's track of one UAV (so it binds); whether a feasible plan exists."""
    rng = np.random.default_rng(200 + seed)
    inst = random_instance(rng, 2, 1 + seed % 3, paper_params(L=2), robust=seed % 2 == 0)
    h = seed % 2
    free = solve_exact(inst)
    inst = inst.replace(keep_in=_wall_before(inst, h, plan_tracks(inst, free.controls)[h, :, :2]))
    inst = inst.replace(terminal=TerminalSet.LEVEL_OFF if seed % 4 == 3 else TerminalSet.NONE)
    assert constraint_margins(plan_tracks(inst, free.controls), inst)[KEEP_IN].min() < 0  # the free optimum leaves
    exact, brute = solve_exact(inst), solve_brute(inst)
    assert exact.status == brute.status
    np.testing.assert_array_equal(exact.sequences, brute.sequences)
    if exact.status.ok:
        assert exact.objective == brute.objective
        assert score_plan(inst, exact.controls).feasible
    return exact.status.ok


def test_tree_exact_equals_enumeration_with_an_area():
    feasible = [_exact_against_brute(seed) for seed in range(8)]
    assert sum(feasible) >= 5  # most seeds keep a plan inside: the optimum moved, not vanished


@pytest.mark.parametrize("terminal", [TerminalSet.NONE, TerminalSet.LEVEL_OFF])
def test_nlp_rows_are_the_smooth_bound_and_imply_the_margins(terminal):
    rng = np.random.default_rng(7)
    inst = random_instance(rng, 2, 1, robust=True)
    free = solve_exact(inst)
    # the wall cuts some random tracks; the box is wide enough for turning discs (R = 168 m)
    inst = inst.replace(keep_in=_wall_before(inst, 0, plan_tracks(inst, free.controls)[0, :, :2], wall=200.0, half=500.0), terminal=terminal)
    problem = build_problem(ProblemShape.of(inst), NmpcOptions(), False)
    g = ca.Function("g", [problem.w, problem.p], [problem.g])
    grid = ControlGrid(inst.params)
    checked = {KEEP_IN: 0, TERMINAL_KEEP_IN: 0}
    areas = [formula(a.vertices) for a in inst.keep_in]
    for _ in range(60):
        controls = rng.uniform(grid.lower, grid.upper, size=(2, inst.L, 3))
        rows = np.asarray(g(initial_vector(problem.variables, inst, controls), problem.parameters.pack(instance_values(inst, False)))).ravel()
        tracks = plan_tracks(inst, controls)
        margins = constraint_margins(tracks, inst)
        at = 0
        for grp in problem.groups:
            got = rows[at : at + grp.size]
            at += grp.size
            if grp.kind is KEEP_IN:
                for h in range(2):
                    p = tracks[h, grp.l, :2]
                    values = [formula_value(p, f, SMOOTH_WIDTH) for f in areas]
                    top = max(values)
                    smooth = top + SMOOTH_WIDTH * math.log(sum(math.exp((v - top) / SMOOTH_WIDTH) for v in values)) - SMOOTH_WIDTH * math.log(2)
                    assert got[h] == pytest.approx((smooth - inst.uav_margins[h]) / 100.0, rel=1e-9, abs=1e-9)
                    if got[h] >= 0:
                        checked[KEEP_IN] += 1
                        assert margins[KEEP_IN][h, grp.l - 1] >= -1e-9
            elif grp.kind is TERMINAL_KEEP_IN and got[0] >= 0:
                checked[TERMINAL_KEEP_IN] += 1
                assert margins[TERMINAL_KEEP_IN][0, 0] >= -1e-9
    assert checked[KEEP_IN] > 0
    assert (checked[TERMINAL_KEEP_IN] > 0) == (terminal is TerminalSet.LEVEL_OFF)


# -- every backend, judged on the truth ---------------------------------------------------------

#: the NLP backends take about 20 s each here
BACKENDS = ("tree-paper", "tree-exact", "tree-brute", pytest.param("nmpc", marks=pytest.mark.slow), pytest.param("hybrid", marks=pytest.mark.slow))


def _outside(log) -> int:
    K = log.slots_done
    xy = log.uav_states[1 : K + 1, :, :2]
    return int(np.sum(signed_distance(xy, np.array(AREA_POINTS)) < -1e-6))


def test_the_area_binds():
    """Without the area, the paper's method leaves it (so the test below means something)."""
    log = Simulation(case1_with("").with_backend("tree-exact").with_run(slots=12)).run()
    assert _outside(log) > 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_stays_in_the_area(backend):
    s = case1_with(AREA).with_backend(backend).with_run(slots=12)
    records = []
    log = Simulation(s).run(on_slot=records.append)
    assert _outside(log) == 0  # by hand, on the truth
    assert compute_metrics(log).violations(KEEP_IN) == 0  # the shared checker on the truth
    for rec in records:
        for inst, result in zip(rec.instances, rec.results):
            if result.status.ok:
                assert constraint_margins(plan_tracks(inst, result.controls), inst)[KEEP_IN].min() >= -1e-6


def test_the_random_baseline_is_judged_by_the_area():
    log = Simulation(case1_with(AREA).with_backend("random").with_run(slots=12)).run()
    assert compute_metrics(log).violations(KEEP_IN) == _outside(log) > 0
