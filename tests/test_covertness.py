"""What covertness is counted on: the sensing constraint ([planner] keep_in_sensing_range,
a SURVEILLANCE-layer spec) and the metrics of a run (each UAV's time beyond the sensing
range, the disguise split by [model] notice_range, the part no node could see), by hand."""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from comparisons.reporting.report import COVERTNESS_HEADER, covertness_rows
from covert_nmpc.config.scenario import load_scenario, parse_scenario, preset_text, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance, constraint_margins, score_plan
from covert_nmpc.model.formulation import Formulation
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs import SENSING_RANGE, Layer
from covert_nmpc.model.specs.sensing import SMOOTH_WIDTH
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.warm_start import initial_vector
from covert_nmpc.sim.metrics import compute_metrics, series
from covert_nmpc.sim.metrics_record import RunMetrics
from covert_nmpc.sim.simulator import Simulation
from tests.support.factories import hand_instance, paper_params, random_instance, stationary_nodes
from tree_search import solve_brute, solve_exact

P = ModelParams()


def states_at(xyz) -> np.ndarray:
    xyz = np.asarray(xyz, dtype=float)
    return np.concatenate([xyz, np.zeros(xyz.shape[:-1] + (2,))], axis=-1)


# -- the sensing constraint ------------------------------------------------------------------

def test_sensing_margins_by_hand_robust_and_consistent():
    """Nodes at (0, 0) and (1000, 0) with Delta = 10 and 5 m; UAV 1 estimated with D = 20;
    R = 300 m. Slant distances of 3-4-5 triangles (200 m across, 150 m up: 250 m)."""
    tracks = states_at(
        [
            [[0, 0, 150], [200, 0, 150], [0, 400, 150], [800, 0, 150]],  # 250 from node 0; 427.2 from it; 250 from node 1
            [[1000, 0, 150], [1000, 200, 150], [500, 0, 150], [1000, 200, 150]],
        ]
    )
    nodes = stationary_nodes(P, [[0.0, 0.0], [1000.0, 0.0]])
    inst = hand_instance(P, tracks[:, 0], nodes, uav_margins=np.array([0.0, 20.0]), node_margins=np.array([10.0, 5.0]), keep_in_sensing_range=300.0)
    m = constraint_margins(tracks, inst)[SENSING_RANGE]
    far = math.hypot(500.0, 150.0)  # UAV 1 halfway: 522.0 from both
    want = [
        [300 - 250 - 10, 300 - math.hypot(400, 150) - 10, 300 - 250 - 5],
        [300 - 250 - 25, max(300 - far - 30, 300 - far - 25), 300 - 250 - 25],
    ]
    np.testing.assert_allclose(m, want, atol=1e-9)
    got = {v.index: v.amount for v in constraint_margins(tracks, inst).violations() if v.constraint is SENSING_RANGE}
    assert set(got) == {(0, 2), (1, 2)} and got[(0, 2)] == pytest.approx(math.hypot(400, 150) + 10 - 300)
    assert SENSING_RANGE.layer is Layer.SURVEILLANCE
    # consistent formulation: the other UAV keeps its own, so its row is loosened by D + Delta
    consistent = constraint_margins(tracks, inst.replace(formulation=Formulation.CONSISTENT))[SENSING_RANGE]
    assert consistent[1, 0] == pytest.approx(300 - 250 + 25) and consistent[0, 0] == pytest.approx(40.0)
    assert SENSING_RANGE not in constraint_margins(tracks, inst.replace(keep_in_sensing_range=None))


def test_instance_files_carry_the_range_and_the_notice_range_and_old_files_load(tmp_path):
    inst = random_instance(np.random.default_rng(1), 2, 1)
    plain = inst.to_dict()
    assert "keep_in_sensing_range" not in plain and "notice_range" not in plain["params"]
    back = PlanningInstance.from_dict(plain)
    assert back.keep_in_sensing_range is None and back.params.notice_range is None
    from dataclasses import replace

    kept = inst.replace(keep_in_sensing_range=800.0, params=replace(inst.params, notice_range=500.0))
    kept.save(tmp_path / "s.json")
    loaded = PlanningInstance.load(tmp_path / "s.json")
    assert loaded.keep_in_sensing_range == 800.0 and loaded.params.notice_range == 500.0
    data = kept.to_dict()
    data["keep_in_sensing_range"] = -1.0
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == "keep_in_sensing_range"


def case1(sensing: str = "", planner: str = "", model: str = "", L: int = 2):
    text = preset_text("paper-case1").replace("L = 3", f"L = {L}")
    text = text.replace("[estimation]\n", "[estimation]\n" + sensing).replace("[planner]\n", "[planner]\n" + planner)
    return parse_scenario(text.replace("fading = 1.0\n", "fading = 1.0\n" + model))


def test_scenario_keys_are_checked_and_round_trip():
    with pytest.raises(InputError) as err:
        case1(planner="keep_in_sensing_range = true\n")
    assert err.value.field == "planner.keep_in_sensing_range" and "sensing_range is unset" in err.value.message
    for sensing, model, field in (("sensing_range = 0.0\n", "", "estimation.sensing_range"), ("", "notice_range = -5.0\n", "model.notice_range")):
        with pytest.raises(InputError) as err:
            case1(sensing=sensing, model=model)
        assert err.value.field == field
    s = case1(sensing="sensing_range = 350.0\n", planner="keep_in_sensing_range = true\n", model="notice_range = 150.0\n")
    again = parse_scenario(scenario_to_toml(s))
    assert again.keep_in_sensing_range == 350.0 and again.model.notice_range == 150.0
    assert case1(sensing="sensing_range = 350.0\n").keep_in_sensing_range is None  # measured against, not kept


def _far_instance(seed: int):
    """A random instance whose unconstrained optimum takes a UAV beyond R, with R set
    between that UAV's start and the optimum's farthest point."""
    rng = np.random.default_rng(300 + seed)
    inst = random_instance(rng, 2, 1 + seed % 3, paper_params(L=2), robust=seed % 2 == 0)
    free = solve_exact(inst)
    d = np.linalg.norm(plan_tracks(inst, free.controls)[:, :, None, :3] - inst.node_trajectories.transpose(1, 0, 2)[None], axis=-1)  # (N, L+1, M)
    nearest = np.min(d + inst.uav_margins[:, None, None] + inst.node_margins[None, None, :], axis=-1)  # robust, (N, L+1)
    h = int(np.argmax(nearest[:, -1] - nearest[:, 0]))
    R = float(nearest[h, 0] + 0.5 * (nearest[h, -1] - nearest[h, 0])) if nearest[h, -1] > nearest[h, 0] else float(nearest[h, 0])
    R = max(R, float(np.max(nearest[:, 0])) + 1.0)  # every UAV starts within
    return inst.replace(keep_in_sensing_range=R), free


def test_tree_exact_equals_enumeration_with_the_sensing_constraint():
    binding = feasible = 0
    for seed in range(8):
        inst, free = _far_instance(seed)
        binding += constraint_margins(plan_tracks(inst, free.controls), inst)[SENSING_RANGE].min() < 0
        exact, brute = solve_exact(inst), solve_brute(inst)
        assert exact.status == brute.status
        np.testing.assert_array_equal(exact.sequences, brute.sequences)
        if exact.status.ok:
            feasible += 1
            assert exact.objective == brute.objective and score_plan(inst, exact.controls).feasible
    assert binding >= 3 and feasible >= 3  # the constraint moved optima that still exist


def test_nlp_rows_are_the_smooth_maximum_and_imply_the_margin():
    rng = np.random.default_rng(9)
    inst = random_instance(rng, 2, 3, robust=True)
    d0 = np.linalg.norm(inst.uav_states[:, None, :3] - inst.node_trajectories[None, :, 0], axis=-1)
    d0 = d0 + inst.uav_margins[:, None] + inst.node_margins[None, :]
    inst = inst.replace(keep_in_sensing_range=float(np.max(np.min(d0, axis=1))) - 10.0)  # the farther UAV starts just beyond
    problem = build_problem(ProblemShape.of(inst), NmpcOptions(), False)
    g = ca.Function("g", [problem.w, problem.p], [problem.g])
    grid = ControlGrid(inst.params)
    R, implied, refused = inst.keep_in_sensing_range, 0, 0
    offsets = inst.uav_margins[:, None] + inst.node_margins[None, :]
    for _ in range(40):
        controls = rng.uniform(grid.lower, grid.upper, size=(2, inst.L, 3))
        rows = np.asarray(g(initial_vector(problem.variables, inst, controls), problem.parameters.pack(instance_values(inst, False)))).ravel()
        tracks = plan_tracks(inst, controls)
        margins = constraint_margins(tracks, inst)[SENSING_RANGE]
        at = 0
        for grp in problem.groups:
            got = rows[at : at + grp.size]
            at += grp.size
            if grp.kind is not SENSING_RANGE:
                continue
            for h in range(2):
                d = np.linalg.norm(tracks[h, grp.l, :3] - inst.node_trajectories[:, grp.l], axis=-1)
                v = R - d - offsets[h]
                top = v.max()
                want = (top + SMOOTH_WIDTH * math.log(np.sum(np.exp((v - top) / SMOOTH_WIDTH))) - SMOOTH_WIDTH * math.log(3)) / R
                assert got[h] == pytest.approx(want, rel=1e-9, abs=1e-12)
                if got[h] >= 0:
                    implied += 1
                    assert margins[h, grp.l - 1] >= -1e-9
                else:
                    refused += 1
    assert implied > 0 and refused > 0


BACKENDS = ("tree-paper", "tree-exact", "tree-brute", pytest.param("nmpc", marks=pytest.mark.slow), pytest.param("hybrid", marks=pytest.mark.slow))
SENSING = "sensing_range = 350.0\n"


def test_without_the_constraint_a_uav_leaves_the_range():
    m = compute_metrics(Simulation(case1(SENSING).with_backend("tree-exact").with_run(slots=12)).run())
    assert m.sensing.beyond_s > 0 and m.violations(SENSING_RANGE) == 0  # measured, not judged: not kept


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_keeps_a_node_within_range(backend):
    s = case1(SENSING, "keep_in_sensing_range = true\n").with_backend(backend).with_run(slots=12)
    log = Simulation(s).run()
    m = compute_metrics(log)
    K = log.slots_done
    d = np.linalg.norm(log.uav_states[1 : K + 1, :, None, :3] - log.node_positions[1 : K + 1, None, :, :], axis=-1)
    assert int(np.sum(np.min(d, axis=-1) > 350.0)) == 0  # by hand, on the truth
    assert m.violations(SENSING_RANGE) == 0 and m.sensing.beyond_s == 0.0


def test_the_random_baseline_is_judged_by_the_range():
    log = Simulation(case1(SENSING, "keep_in_sensing_range = true\n").with_backend("random").with_run(slots=12)).run()
    m = compute_metrics(log)
    K = log.slots_done
    d = np.linalg.norm(log.uav_states[1 : K + 1, :, None, :3] - log.node_positions[1 : K + 1, None, :, :], axis=-1)
    beyond = int(np.sum(np.min(d, axis=-1) > 350.0))
    assert m.violations(SENSING_RANGE) == beyond > 0 and m.sensing.beyond_s == beyond * 1.0


# -- the metrics on a hand-made log ------------------------------------------------------------

def _hand_log():
    """Three slots of paper-case1 (tau = 1 s), positions set by hand: one node at the
    origin, the others 5 km away; UAV 1 at 100, 300, 600 m (slant) from it at t_1..t_3,
    UAV 2 at 600, 100 m and gone from t_3 on. Sensing range 400 m, notice range 200 m."""
    s = case1(SENSING.replace("350.0", "400.0"), model="notice_range = 200.0\n").with_backend("random").with_run(slots=3)
    log = Simulation(s).run()
    log.node_positions[:] = [[0.0, 0.0, 0.0], [5000.0, 0.0, 0.0], [0.0, 5000.0, 0.0]]
    z = 60.0
    for h, xs in enumerate(([50.0, 100.0, 300.0, 600.0], [500.0, 600.0, 100.0, 100.0])):
        for k, x in enumerate(xs):
            log.uav_states[k, h, :3] = [math.sqrt(x * x - z * z) if x > z else 0.0, 0.0, z]
    log.alive[3:, 1] = False
    return log


def test_the_metrics_by_hand():
    log = _hand_log()
    m = compute_metrics(log)
    u1, u2 = m.per_uav
    # beyond 400 m at the closing instants: UAV 1 at t_3 (600 m), UAV 2 at t_1 (600 m); UAV 2 flew 2 slots
    assert (u1.sensing.beyond_s, u1.sensing.flight_s, u1.sensing.farthest_m) == (1.0, 3.0, pytest.approx(600.0))
    assert (u2.sensing.beyond_s, u2.sensing.flight_s, u2.sensing.farthest_m) == (1.0, 2.0, pytest.approx(600.0))
    assert m.sensing.beyond_s == 2.0 and m.sensing.flight_s == 5.0 and m.sensing.share == pytest.approx(0.4)
    g = series(log).disguise  # (K, N, M), NaN where not flown
    # within 200 m of node 0 only: UAV 1 slot 0 (100 m); UAV 2 slot 1 (100 m); nothing else within
    within = g[0, 0, 0] + g[1, 1, 0]
    unseen = np.nansum(g[1:, 0]) + np.nansum(g[0, 1])  # UAV 1 in slots 1-2, UAV 2 in slot 0: beyond every node
    split = m.disguise_split
    assert split.within == pytest.approx(within) and split.beyond == pytest.approx(np.nansum(g) - within)
    assert split.unseen == pytest.approx(unseen) and split.pair_slots == 5 * 3
    assert split.mean(split.within) + split.mean(split.beyond) == pytest.approx(m.disguise_mean_per_uav_per_node_per_slot)
    assert u2.disguise_split.within == pytest.approx(g[1, 1, 0]) and u2.disguise_split.pair_slots == 2 * 3
    d = m.to_dict()
    assert d["sensing_range_m"] == 400.0 and d["notice_range_m"] == 200.0 and d["beyond_sensing_share"] == pytest.approx(0.4)
    assert d["per_uav"][0]["beyond_sensing_s"] == 1.0 and d["disguise_unseen"] == pytest.approx(unseen)
    assert RunMetrics.from_dict(d) == m and RunMetrics.from_dict(d).to_dict() == d


def test_without_the_ranges_nothing_is_written():
    log = Simulation(load_scenario("paper-case1").with_backend("random").with_run(slots=2)).run()
    d = compute_metrics(log).to_dict()
    assert not {k for k in d if "sensing" in k and k != "sensing_range_violations" or "notice" in k or "unseen" in k}
    assert compute_metrics(log).sensing is None and compute_metrics(log).disguise_split is None


def test_the_summary_and_the_report_show_them(capsys):
    from covert_nmpc.cli import _print_run_summary

    m = compute_metrics(_hand_log())
    _print_run_summary(SimpleNamespace(out_dir="runs/x", metrics=m))
    out = capsys.readouterr().out
    assert "beyond the sensing range (400 m): UAV1 1 s (33.3 %, farthest 600.00 m from the nearest node), UAV2 1 s (50.0 %" in out
    split = m.disguise_split
    assert f"disguise within the notice range (200 m) {split.mean(split.within):.2f}, beyond it {split.mean(split.beyond):.2f}" in out
    rows = covertness_rows([m])
    col = dict(zip(COVERTNESS_HEADER, rows[0]))
    assert col["sensing range (m)"] == "400" and col["notice range (m)"] == "200"
    assert col["beyond sensing range (% of flight time)"] == "40.0 (n = 1)" and col["farthest from the nearest node (m)"] == "600 (n = 1)"
    assert covertness_rows([compute_metrics(Simulation(load_scenario("paper-case1").with_backend("random").with_run(slots=2)).run())]) == []
