"""The average-distance requirement (12)/(20) as a rolling window with memory
(docs/model.md sections 5 and 11): margins by hand, the instance format's history,
every backend on the spec's margins, and the closed loop judged on the truth."""

from __future__ import annotations

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.cli import main
from covert_nmpc.config.scenario import load_scenario, parse_scenario, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.model import Constraint, ModelParams, PlanningInstance, constraint_margins
from covert_nmpc.model.history import AvgConstraint, AvgHistory
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs import AVG_DISTANCE
from covert_nmpc.model.tolerance import FEASIBILITY_TOL
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.constraints import constraint_bounds
from covert_nmpc.nmpc.warm_start import initial_vector
from covert_nmpc.planners import PlannerContext, PlanStatus, make_planner
from covert_nmpc.sim.simulator import Simulation
from covert_nmpc.sim.truth import judge_run
from tests.support.factories import random_instance

ROLLING = AvgConstraint.ROLLING


def _hand_instance(history_length: int = 2, W: int = 3) -> tuple[PlanningInstance, np.ndarray]:
    """Two UAVs on straight lines away from one node at the origin; L = 2, W = 3.

    UAV 0 (the planner, S = 100) at x = 200, 210 (flown), 220, 230 (planned); UAV 1
    (S = 50, margins 10, 12 then, 15 now) at y = 100, 110, 120, 130; the node's margins
    5, 6 then, 7 now.
    """
    params = ModelParams(L=2, avg_window=W)
    past = np.array([[[200.0, 0, 0], [0, 100.0, 0]], [[210.0, 0, 0], [0, 110.0, 0]]])
    history = AvgHistory(past, np.array([[0.0, 10.0], [0.0, 12.0]]), np.zeros((2, 1, 3)), np.array([[5.0], [6.0]]))
    if history_length < 2:
        history = AvgHistory(*(a[2 - history_length :] for a in (history.uav_positions, history.uav_margins, history.node_positions, history.node_margins)))
    instance = PlanningInstance(
        params=params,
        planner=0,
        uav_states=np.array([[210.0, 0, 0, 0, 0], [0, 110.0, 0, 0, 0]]),
        uav_S=np.array([100.0, 50.0]),
        uav_margins=np.array([0.0, 15.0]),
        node_trajectories=np.zeros((1, 3, 3)),
        node_margins=np.array([7.0]),
        avg_constraint=ROLLING,
        history=history,
    )
    tracks = np.zeros((2, 3, 5))
    tracks[0, :, 0] = [210.0, 220.0, 230.0]
    tracks[1, :, 1] = [110.0, 120.0, 130.0]
    return instance, tracks


def test_rolling_margins_are_the_hand_computed_window_means():
    instance, tracks = _hand_instance()
    m = constraint_margins(tracks, instance).avg_distance
    # window ending at l = 1: instants -1, 0, 1; at l = 2: instants 0, 1, 2 (lower bounds d - D - E)
    uav0 = [((200 - 5) + (210 - 6) + (220 - 7)) / 3 - 100, ((210 - 6) + (220 - 7) + (230 - 7)) / 3 - 100]
    uav1 = [((100 - 10 - 5) + (110 - 12 - 6) + (120 - 15 - 7)) / 3 - 50, ((110 - 12 - 6) + (120 - 15 - 7) + (130 - 15 - 7)) / 3 - 50]
    np.testing.assert_allclose(m, [uav0, uav1], rtol=0, atol=1e-9)
    # a history of one instant keeps only the window ending at l = 2
    short, _ = _hand_instance(history_length=1)
    np.testing.assert_allclose(constraint_margins(tracks, short).avg_distance, [[uav0[1]], [uav1[1]]], rtol=0, atol=1e-9)
    # the horizon rule of the same tracks: the mean over l = 1, 2 against S + D + E
    horizon = instance.replace(avg_constraint=AvgConstraint.HORIZON, history=None)
    np.testing.assert_allclose(constraint_margins(tracks, horizon).avg_distance, [[225 - 107], [125 - 72]], rtol=0, atol=1e-9)


def test_the_nominal_windows_drop_the_flown_margins_too():
    instance, tracks = _hand_instance()
    m = constraint_margins(tracks, instance.nominal()).avg_distance
    np.testing.assert_allclose(m, [[(200 + 210 + 220) / 3 - 100, (210 + 220 + 230) / 3 - 100], [110 - 50, 120 - 50]], rtol=0, atol=1e-9)


def test_a_violated_window_is_named_by_uav_node_and_end():
    instance, tracks = _hand_instance()
    close = instance.replace(uav_S=np.array([100.0, 95.0]))  # UAV 1: windows 91.7 and 99.3 m against 95 m
    (violation,) = [v for v in constraint_margins(tracks, close).violations() if v.constraint is AVG_DISTANCE]
    assert violation.index == (1, 0, 1)
    assert violation.amount == pytest.approx(95 - 275 / 3)


def test_no_window_without_its_flown_instants():
    """At the first slot (no history) a window of W > L instants reaches before the flight: none is kept."""
    instance, tracks = _hand_instance()
    start = instance.replace(history=None)
    assert constraint_margins(tracks, start).avg_distance.shape == (2, 0)


@pytest.mark.parametrize(
    "changes,field",
    [
        ({"avg_window": 0}, "params.avg_window"),
        ({"avg_window": 2.5}, "params.avg_window"),
        ({"avg_window": True}, "params.avg_window"),
        ({"avg_window": 101}, "params.avg_window"),
    ],
)
def test_avg_window_must_be_a_whole_number_of_slots(changes, field):
    with pytest.raises(InputError) as err:
        ModelParams(**changes)
    assert err.value.field == field and str(changes["avg_window"]) in err.value.message
    assert ModelParams(L=4).W == 4 and ModelParams(L=4, avg_window=2).W == 2


def test_bad_histories_are_refused_with_their_field():
    instance, _ = _hand_instance()
    with pytest.raises(InputError) as err:
        instance.replace(avg_constraint=AvgConstraint.HORIZON)
    assert err.value.field == "history"
    with pytest.raises(InputError) as err:  # W = 2 reaches back one flown instant
        instance.replace(params=ModelParams(L=2, avg_window=2))
    assert err.value.field == "history" and "got 2" in err.value.message
    h = instance.history
    with pytest.raises(InputError) as err:
        instance.replace(history=AvgHistory(h.uav_positions, h.uav_margins + 1.0, h.node_positions, h.node_margins))
    assert err.value.field == "history[0].uav_margins" and "own position" in err.value.message
    data = instance.to_dict()
    data["history"][1]["node_margins"] = [-1.0]
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == "history[1].node_margins"
    data = instance.to_dict()
    data["history"][0]["uav_positions"] = [[0, 0, 0]]
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == "history[0].uav_positions"
    data = instance.to_dict()
    data["avg_constraint"] = "sliding"
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == "avg_constraint" and "sliding" in err.value.message


def test_instance_with_history_round_trips(tmp_path):
    instance, tracks = _hand_instance()
    path = tmp_path / "inst.json"
    instance.save(path)
    data = json.loads(path.read_text())
    assert data["format"] == "covert-instance/2" and data["avg_constraint"] == "rolling"
    assert data["params"]["avg_window"] == 3 and len(data["history"]) == 2
    back = PlanningInstance.load(path)
    assert back.avg_constraint is ROLLING and back.params == instance.params
    for name in ("uav_positions", "uav_margins", "node_positions", "node_margins"):
        np.testing.assert_array_equal(getattr(back.history, name), getattr(instance.history, name))
    np.testing.assert_array_equal(constraint_margins(tracks, back).avg_distance, constraint_margins(tracks, instance).avg_distance)


def test_version_1_files_load_as_the_paper_rule():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "comparisons" / "data" / "tight"
    path = root / "tight_00_N2_M2.json"
    data = json.loads(path.read_text())
    assert data["format"] == "covert-instance/1"
    instance = PlanningInstance.load(path)
    assert instance.avg_constraint is AvgConstraint.HORIZON and instance.history is None
    assert instance.params.W == instance.L and "avg_window" not in instance.to_dict()["params"]
    data["history"] = []
    with pytest.raises(InputError) as err:  # version 1 has no history
        PlanningInstance.from_dict(data)
    assert err.value.field == "history"


def test_planner_table_takes_avg_constraint():
    s = load_scenario("paper-case1")
    assert s.planner.avg_constraint is AvgConstraint.HORIZON
    text = scenario_to_toml(s).replace('avg_constraint = "horizon"', 'avg_constraint = "rolling"')
    assert parse_scenario(text).planner.avg_constraint is ROLLING
    with pytest.raises(InputError) as err:
        parse_scenario(text.replace('avg_constraint = "rolling"', 'avg_constraint = "sliding"'))
    assert err.value.field == "planner.avg_constraint"


def _rolling_random(seed: int, W: int) -> PlanningInstance:
    """A random instance with rolling windows and a random history of W - 1 instants."""
    rng = np.random.default_rng(seed)
    base = random_instance(rng, 2, 2)
    H = W - 1
    states = base.uav_states[:, :3]
    history = AvgHistory(
        states[None] + rng.uniform(-60, 60, (H, 2, 3)),
        np.where(np.arange(2) == base.planner, 0.0, rng.uniform(0, 20, (H, 2))),
        base.node_trajectories[None, :, 0] + rng.uniform(-20, 20, (H, 2, 3)) * [1, 1, 0],
        rng.uniform(0, 20, (H, 2)),
    )
    return base.replace(params=dataclasses.replace(base.params, avg_window=W), avg_constraint=ROLLING, history=history)


@pytest.mark.parametrize("W", [2, 5])
def test_nlp_rows_are_the_scaled_rolling_margins(W):
    inst = _rolling_random(7, W)
    rng = np.random.default_rng(8)
    shape = ProblemShape.of(inst)
    assert shape.key("avg_distance") == ("rolling", W)
    problem = build_problem(shape, NmpcOptions(), stagewise=False)
    from covert_nmpc.model import ControlGrid

    grid = ControlGrid(inst.params)
    controls = rng.uniform(grid.lower, grid.upper, size=(inst.n_uavs, inst.L, 3))
    w = initial_vector(problem.variables, inst, controls)
    p = problem.parameters.pack(instance_values(inst, with_signs=False))
    g = np.asarray(ca.Function("g", [problem.w, problem.p], [problem.g])(w, p), dtype=float).reshape(-1)
    lbg, _ = constraint_bounds(list(problem.groups), inst, 0.0)
    at = 0
    for grp in problem.groups:
        if grp.kind is Constraint.AVG_DISTANCE:
            rows, lower = g[at : at + grp.size].reshape(2, 2, inst.L), lbg[at : at + grp.size].reshape(2, 2, inst.L)
        at += grp.size
    m = constraint_margins(plan_tracks(inst, controls), inst).avg_distance.reshape(2, 2, -1)  # (h, j, kept windows)
    kept = np.isfinite(lower[0, 0])
    thr = inst.uav_S[:, None] + inst.uav_margins[:, None] + inst.node_margins[None, :]
    np.testing.assert_allclose(rows[..., kept] * np.maximum(thr, 1.0)[..., None], m, rtol=0, atol=1e-9)
    assert kept.sum() == m.shape[-1] and np.all(np.isneginf(lower[..., ~kept]))


def test_fatrop_refuses_rolling_windows():
    shape = ProblemShape.of(_rolling_random(7, 2))
    with pytest.raises(InputError) as err:
        build_problem(shape, NmpcOptions(), stagewise=True)
    assert err.value.field == "avg_constraint"


def _away_from_the_node() -> tuple[PlanningInstance, PlanningInstance]:
    """One UAV and one node (L = 2, W = 3) as the horizon rule and as a rolling plan whose
    flown instant l = -1 was 60 m from the node, with S_0 set so that the window ending
    at l = 1 needs d(1) halfway between the horizon plan's d(1) (it approaches the node)
    and the largest d(1) a first command reaches."""
    from covert_nmpc.model import ControlGrid, step

    params = ModelParams(L=2, avg_window=3)
    base = random_instance(np.random.default_rng(3), 1, 1, params=params)
    state, node, E = base.uav_states[0], base.node_trajectories[0], float(base.node_margins[0])
    paper = make_planner("tree-exact", PlannerContext(uav=0)).plan(base)
    d1_paper = np.linalg.norm(plan_tracks(base, paper.controls)[0, 1, :3] - node[1])
    reach = max(np.linalg.norm(step(state, c, params.tau, params.g)[:3] - node[1]) for c in ControlGrid(params).commands)
    assert reach > d1_paper + 10.0  # room between the two
    x = (d1_paper + reach) / 2
    d0 = np.linalg.norm(state[:3] - node[0])
    S = ((60.0 - E) + (d0 - E) + (x - E)) / 3
    past = np.array([[node[0] + [0.0, 0.0, 60.0]], [state[:3]]])
    history = AvgHistory(past, np.zeros((2, 1)), np.stack([node[:1], node[:1]]), np.full((2, 1), E))
    horizon = base.replace(uav_S=np.array([S]))
    return horizon, horizon.replace(avg_constraint=ROLLING, history=history)


@pytest.mark.parametrize("backend", ["tree-exact", "tree-paper", "tree-brute", "nmpc", "hybrid"])
def test_every_backend_keeps_the_windows_the_spec_keeps(backend):
    horizon, rolling = _away_from_the_node()
    paper = make_planner(backend, PlannerContext(uav=0)).plan(horizon)
    assert paper.status.ok, paper.message
    assert np.min(constraint_margins(plan_tracks(rolling, paper.controls), rolling).avg_distance) < -FEASIBILITY_TOL
    result = make_planner(backend, PlannerContext(uav=0)).plan(rolling)
    assert result.status.ok, result.message
    assert np.min(constraint_margins(plan_tracks(rolling, result.controls), rolling).avg_distance) >= -FEASIBILITY_TOL


def test_solve_on_a_dumped_instance_reproduces_the_step(tmp_path, capsys):
    s = load_scenario("paper-case1").with_backend("tree-exact").with_run(slots=4)
    s = dataclasses.replace(s, planner=dataclasses.replace(s.planner, avg_constraint=ROLLING), model=dataclasses.replace(s.model, avg_window=3))
    log = Simulation(s, dump_dir=tmp_path).run()
    instance = PlanningInstance.load(tmp_path / "slot0003_uav1.json")
    assert instance.avg_constraint is ROLLING and instance.history.length == 2
    # the last flown instant is the plan's start: its own row is its own state, exactly
    np.testing.assert_array_equal(instance.history.uav_positions[-1, 1], instance.uav_states[1, :3])
    np.testing.assert_array_equal(instance.history.uav_positions[-2, 1], log.uav_states[2, 1, :3])
    # the others and the nodes as UAV 1 estimated them at slot 2, with the margins it used then
    np.testing.assert_array_equal(instance.history.uav_positions[-2], log.est_uav_states[2, 1, :, :3])
    np.testing.assert_array_equal(instance.history.uav_margins[-2], log.uav_margins[2, 1])
    np.testing.assert_array_equal(instance.history.node_positions[-2], log.est_node_trajectories[2, 1, :, 0])
    np.testing.assert_array_equal(instance.history.node_margins[-2], log.node_margins[2, 1])
    result = make_planner("tree-exact", PlannerContext(uav=1)).plan(instance)
    np.testing.assert_array_equal(result.controls, log.plans[3, 1])
    assert main(["solve", str(tmp_path / "slot0003_uav1.json"), "--backend", "tree-exact", "--json"]) == 0
    np.testing.assert_allclose(json.loads(capsys.readouterr().out)["controls"], log.plans[3, 1], rtol=0, atol=1e-12)
    assert PlanningInstance.load(tmp_path / "slot0000_uav0.json").history.length == 0


# -- the closed loop, judged on the truth ----------------------------------------------------
def _flown(mode: AvgConstraint):
    """paper-case2 (its thresholds and bounded errors) with nmpc, L = 6 and W = 3, 15 slots."""
    s = load_scenario("paper-case2").with_backend("nmpc").with_horizon(6).with_run(slots=15)
    s = dataclasses.replace(s, model=dataclasses.replace(s.model, avg_window=3), planner=dataclasses.replace(s.planner, avg_constraint=mode))
    log = Simulation(s).run()
    verdict = judge_run(log, FEASIBILITY_TOL)[AVG_DISTANCE]
    ok = np.isin(log.status, [PlanStatus.OPTIMAL.code, PlanStatus.FEASIBLE.code])  # (K, N)
    ends = np.arange(verdict.bad.size) + 3  # window w: instants w+1..w+W
    # a flown window of UAV h ending at t_T is the one its own plan at slot T-1 kept first
    return verdict, ok[ends - 1]


def test_rolling_windows_hold_on_the_truth_after_every_feasible_step():
    verdict, own_ok = _flown(ROLLING)
    assert verdict.bad.size == 13 and own_ok.sum() >= 20  # windows of W = 3 (not L = 6), enough of them judged
    assert not np.any(verdict.bad_uav & own_ok), np.argwhere(verdict.bad_uav & own_ok)


def test_the_horizon_rule_beyond_W_flies_the_rolling_windows():
    """The mean over L = 6 slots is no window of W = 3 (it broke flown windows after
    feasible steps): a plan longer than W keeps the rolling windows under either rule."""
    s = load_scenario("paper-case2").with_backend("nmpc").with_horizon(6)  # W = the scenario's L = 3
    assert s.planner.avg_constraint is AvgConstraint.HORIZON and s.avg_rule is ROLLING
    assert dataclasses.replace(s, model=dataclasses.replace(s.model, avg_window=6)).avg_rule is AvgConstraint.HORIZON  # L = W: the paper's (12)
    verdict, own_ok = _flown(AvgConstraint.HORIZON)
    assert verdict.bad.size == 13 and not np.any(verdict.bad_uav & own_ok)


def test_run_says_it_flies_rolling_windows_and_judges_windows_of_W(tmp_path, capsys):
    from covert_nmpc.config.scenario import preset_text
    from covert_nmpc.sim.log import SimLog

    text = preset_text("paper-case2").replace("L = 3\n", "L = 3\navg_window = 2\n").replace("[planner]\n", '[planner]\navg_constraint = "rolling"\n')
    path = tmp_path / "rolling.toml"
    path.write_text(text)
    out = tmp_path / "run"
    assert main(["run", str(path), "--backend", "tree-exact", "--slots", "6", "--no-plots", "--out", str(out)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == "paper-case2: backend tree-exact, horizon 3, robust constraints, rolling average-distance windows of 2 slots, 6 slots, seed 2"
    assert judge_run(SimLog.load(out / "log.npz"), FEASIBILITY_TOL)[AVG_DISTANCE].bad.size == 5  # windows t_1..t_2 to t_5..t_6


def test_the_memory_keeps_the_last_instants_without_a_gap_or_a_lost_uav():
    from covert_nmpc.sim.estimation import Estimate
    from covert_nmpc.sim.memory import WindowMemory

    def estimate(x: float, lost: bool = False) -> Estimate:
        uavs = np.array([[x, 0, 100, 0, 0], [np.nan if lost else -x, 0, 100, 0, 0]])
        nodes = np.full((1, 4, 3), x / 10)
        return Estimate(uavs, nodes, np.array([0.0, 10.0]), np.array([20.0]), np.array([True, not lost]), np.zeros(2), np.zeros(1))

    memory = WindowMemory(keep=3, n_nodes=1)
    memory.record(0, estimate(0.0))  # the start t_0 is not a flown instant
    assert memory.history(0, np.array([0, 1])).length == 0
    for k, lost in ((1, False), (2, True), (3, False), (4, False)):
        memory.record(k, estimate(float(k), lost))
    both = memory.history(4, np.array([0, 1]))
    np.testing.assert_array_equal(both.uav_positions[:, :, 0], [[3, -3], [4, -4]])  # back to the instant UAV 1 was lost
    own = memory.history(4, np.array([0]))
    np.testing.assert_array_equal(own.uav_positions[:, 0, 0], [2, 3, 4])  # the last keep = W - 1 instants
    np.testing.assert_array_equal(own.node_positions[:, 0, 0], [0.2, 0.3, 0.4])
    np.testing.assert_array_equal(own.node_margins, [[20.0]] * 3)
    assert memory.history(6, np.array([0])).length == 0  # slot 5 not recorded: a gap
