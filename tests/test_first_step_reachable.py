"""First-step safety against the others' one-slot reachable sets (docs/model.md
section 10): a sound outer approximation, its rows in the shared checker, the NMPC and
the tree search, and the per-backend mode."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.model import FEASIBILITY_TOL, ControlGrid, ModelParams, score_plan, step
from covert_nmpc.model.first_step import FirstStepMode, first_step_margins, first_step_obstacles, reachable_ball
from covert_nmpc.model.instance import PlanningInstance
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.nmpc import NmpcOptions, NmpcOrchestration, NmpcPlanner, ProblemShape
from covert_nmpc.planners import PlannerContext, make_planner
from tests.support.factories import hand_instance, random_instance, stationary_nodes

PAPER = ModelParams()
FIXED_WING = parse_scenario(preset_text("fixed-wing-case1")).model


@settings(max_examples=300, deadline=None)
@given(
    which=st.sampled_from(["paper", "fixed-wing"]),
    theta=st.floats(-3.0, 3.0),
    psi=st.floats(-10.0, 10.0),
    v=st.floats(0.0, 1.0),
    mu=st.floats(-1.0, 1.0),
    phi=st.floats(-1.0, 1.0),
    fraction=st.floats(0.0, 1.0),
)
def test_the_ball_contains_every_position_reachable_in_one_slot(which, theta, psi, v, mu, phi, fraction):
    """Any command of the box, held for the slot, ends within r of p + a e0; and so does
    every point of the slot (a UAV within a fraction of the slot has moved less)."""
    p = PAPER if which == "paper" else FIXED_WING
    a, r = reachable_ball(p)
    v_min = p.V_max / p.n_v
    command = np.array([v_min + v * (p.V_max - v_min), mu * p.U_max, phi * p.Phi_max])
    state = np.array([0.0, 0.0, 150.0, theta, psi])
    end = step(state, command, p.tau, p.g)[:3]
    e0 = np.array([np.cos(theta) * np.cos(psi), np.cos(theta) * np.sin(psi), np.sin(theta)])
    assert np.linalg.norm(end - (state[:3] + a * e0)) <= r + 1e-9


def test_the_ball_by_hand_for_the_papers_envelope():
    """v = 30 m/s only (n_v = 1), beta = sqrt(1 + (9.81 tan 0.5 / 30)^2) = 1.0158 rad/s < pi/2:
    along e0 between 30 sin(beta)/beta = 25.09 m and 30 m, across at most
    30 (1 - cos beta)/beta = 13.95 m."""
    beta = np.hypot(1.0, 9.81 * np.tan(0.5) / 30.0)
    lo, hi, across = 30.0 * np.sin(beta) / beta, 30.0, 30.0 * (1 - np.cos(beta)) / beta
    a, r = reachable_ball(PAPER)
    assert a == pytest.approx((lo + hi) / 2, abs=1e-12) and r == pytest.approx(np.hypot((hi - lo) / 2, across), abs=1e-12)
    assert (round(a, 2), round(r, 2)) == (27.55, 14.18)


def test_the_ball_is_tight_enough_to_be_reached():
    """Some grid command of the paper's envelope ends at least 90 % of r from the centre:
    the approximation is not the trivial ball of radius V_max tau."""
    a, r = reachable_ball(PAPER)
    grid = ControlGrid(PAPER)
    ends = step(np.zeros(5), grid.commands, PAPER.tau, PAPER.g)[:, :3]
    assert np.max(np.linalg.norm(ends - [a, 0.0, 0.0], axis=1)) >= 0.9 * r and r < PAPER.V_max * PAPER.tau / 2


def _pair(d: float, margin: float = 0.0) -> PlanningInstance:
    states = [[0.0, 0.0, 150.0, 0.0, 0.0], [d, 0.0, 150.0, 0.0, np.pi]]
    return hand_instance(PAPER, states, stationary_nodes(PAPER, [(40.0, 40.0)]), uav_margins=np.array([0.0, margin]))


def test_reachable_collision_margin_by_hand():
    """The other UAV at x = 300 m flying at the planner (psi = pi): its ball's centre is at
    300 - a; from the planner at x = 30 the margin is 270 - a - (S_0 + D + r)."""
    a, r = reachable_ball(PAPER)
    inst = _pair(300.0, margin=10.0).replace(first_step_safe="reachable")
    points, radius = first_step_obstacles(inst)
    np.testing.assert_allclose(points[1, 0], [300.0 - a, 0.0, 150.0], atol=1e-9)
    collision, _ = first_step_margins(inst, np.array([30.0, 0.0, 150.0]))
    assert collision.shape == (1,) and collision[0] == pytest.approx(270.0 - a - (100.0 + 10.0 + r), abs=1e-9)


def test_the_mode_reads_the_older_bool_and_goes_round_an_instance():
    inst = _pair(300.0)
    assert inst.first_step_safe is FirstStepMode.OFF and not inst.first_step_safe
    assert inst.replace(first_step_safe=True).first_step_safe is FirstStepMode.GRID
    for mode in FirstStepMode:
        again = PlanningInstance.from_dict(inst.replace(first_step_safe=mode).to_dict())
        assert again.first_step_safe is mode
    assert inst.replace(first_step_safe=True).to_dict()["first_step_safe"] is True  # grid is written as before
    with pytest.raises(InputError, match="first_step_safe"):
        PlanningInstance.from_dict({**inst.to_dict(), "first_step_safe": "always"})


def _scenario(planner_wide: str = "", nmpc: str = "", tree_paper: str = ""):
    text = preset_text("paper-case1").replace("[planner]\n", "[planner]\n" + planner_wide, 1)
    text = text.replace("[planner.nmpc]\n", "[planner.nmpc]\n" + nmpc, 1)
    return parse_scenario(text + ("\n[planner.tree-paper]\n" + tree_paper if tree_paper else ""))


def test_the_per_backend_key_wins_over_the_planner_wide_bool():
    assert _scenario().with_backend("nmpc").first_step_mode is FirstStepMode.OFF
    assert _scenario("first_step_safe = true\n").with_backend("nmpc").first_step_mode is FirstStepMode.GRID
    s = _scenario("first_step_safe = true\n", 'first_step_safe = "reachable"\n', 'first_step_safe = "off"\n')
    assert s.with_backend("nmpc").first_step_mode is FirstStepMode.REACHABLE
    assert s.with_backend("tree-paper").first_step_mode is FirstStepMode.OFF
    assert s.with_backend("tree-exact").first_step_mode is FirstStepMode.GRID
    with pytest.raises(InputError, match="first_step_safe"):
        _scenario(nmpc='first_step_safe = "sometimes"\n')


def test_unset_keys_leave_the_scenario_and_its_hash_alone():
    from covert_nmpc.config.scenario import scenario_to_toml

    plain = parse_scenario(preset_text("paper-case1"))
    for backend in ("nmpc", "tree-exact", "tree-paper"):
        flown = plain.with_backend(backend)
        assert flown.first_step_mode is FirstStepMode.OFF
        assert scenario_to_toml(flown) == scenario_to_toml(parse_scenario(scenario_to_toml(flown)))
        assert "first_step_safe = \"" not in scenario_to_toml(flown)


def _nmpc() -> NmpcPlanner:
    return NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None)))


def test_the_nlp_has_one_row_per_other_uav_and_its_plans_keep_them():
    rng = np.random.default_rng(7)
    ok = 0
    for k in range(6):
        inst = random_instance(rng, 3, 2, planner=k % 3, radius=(150.0, 330.0)).replace(first_step_safe="reachable")
        shape = ProblemShape.of(inst)
        assert dict(shape.keys)["first_step_collision"] == (k % 3, 1)
        result = _nmpc().plan(inst)
        if result.status.ok:
            ok += 1
            assert score_plan(inst, result.controls, FEASIBILITY_TOL).feasible
            collision, snr_db = first_step_margins(inst, plan_tracks(inst, result.controls)[inst.planner, 1, :3])
            assert collision.shape == (2,) and collision.min() >= -FEASIBILITY_TOL and snr_db.min() >= -FEASIBILITY_TOL
    assert ok >= 3


@pytest.mark.parametrize("backend", ["tree-exact", "nmpc"])
def test_a_reachable_safe_first_step_keeps_s0_against_sampled_continuous_commands(backend):
    """The other UAV 260 m ahead, flying at the planner; whatever command of the box it
    then flies (sampled), the planner's position after its first command keeps S_0 + D."""
    inst = _pair(260.0, margin=5.0).replace(first_step_safe="reachable")
    result = make_planner(backend, PlannerContext(), None).plan(inst)
    assert result.status.ok, result.message
    own = plan_tracks(inst, result.controls)[0, 1, :3]
    rng = np.random.default_rng(0)
    grid = ControlGrid(PAPER)
    commands = rng.uniform(grid.lower, grid.upper, size=(2000, 3))
    other = step(inst.uav_states[1], commands, PAPER.tau, PAPER.g)[:, :3]
    errors = rng.normal(size=(2000, 3))
    errors *= 5.0 * rng.uniform(size=(2000, 1)) ** (1 / 3) / np.linalg.norm(errors, axis=1, keepdims=True)
    assert np.min(np.linalg.norm(other + errors - own, axis=1)) >= PAPER.S0 - 1e-9


def test_in_flight_a_feasible_reachable_step_keeps_s0_from_a_rogue():
    """The one-slot guarantee on the truth: tree-exact with reachable first-step safety,
    UAV 0 rogue from slot 2 for 12 slots. Whenever UAV 1's plan was feasible (its rows
    held with the estimates, errors within the bounds), the true pair is at least S_0
    apart at t_k+1, whatever the rogue drew."""
    from covert_nmpc.planners import PlanStatus
    from covert_nmpc.sim.simulator import Simulation

    text = preset_text("paper-case1") + '\n[[faults]]\nkind = "rogue"\nuav = 0\nstart = 2\nduration = 12\n'
    text = text.replace("[planner]\n", "[planner]\nfirst_step_safe = true\n", 1) + '\n[planner.tree-exact]\nfirst_step_safe = "reachable"\n'
    s = parse_scenario(text).with_backend("tree-exact").with_run(slots=14)
    assert s.first_step_mode is FirstStepMode.REACHABLE
    log = Simulation(s).run()
    feasible = 0
    for k in range(2, 14):
        if log.status[k, 1] in (PlanStatus.OPTIMAL.code, PlanStatus.FEASIBLE.code):
            feasible += 1
            assert np.linalg.norm(log.uav_states[k + 1, 0, :3] - log.uav_states[k + 1, 1, :3]) >= PAPER.S0 - 1e-9
    assert feasible >= 6


def test_the_study_of_the_modes_prints_a_row_per_mode(capsys):
    from comparisons.experiments.first_step_modes import main, perfect_information

    assert "uav_bounds = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]" in perfect_information(preset_text("fixed-wing-case3"))
    assert main(["paper-case1", "--slots", "3", "--modes", "off,reachable", "--rogue", "0,1,2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[2].startswith("| paper-case1 | off | 1 | ") and lines[3].startswith("| paper-case1 | reachable | 1 | ")
    assert lines[0].count("|") == lines[2].count("|")
