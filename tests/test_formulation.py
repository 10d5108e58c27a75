"""The consistent formulation and the level-off terminal set (docs/model.md section 14)
against the paper's: the other UAVs' own-safety rows loosened by the error bounds, the
pairs of two other UAVs, the terminal set and its invariance, the instance and scenario
fields, a closed loop of a fixed-wing preset, and the classifier of infeasible steps."""

from __future__ import annotations

import numpy as np
import pytest

from comparisons.experiments.infeasible_causes import run_causes, shifted_snr, step_causes
from covert_nmpc.cli import main
from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.model import Constraint, ControlGrid, ModelParams, PlanningInstance, constraint_margins, score_plan
from covert_nmpc.model.formulation import Formulation, TerminalSet
from covert_nmpc.model.kinematics import rollout
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs import ALTITUDE, FLIGHT_PATH, TERMINAL_ALTITUDE, TERMINAL_THETA
from covert_nmpc.model.specs.base import Layer
from covert_nmpc.sim.log import SimLog
from covert_nmpc.solve import solve_instance
from tests.support.factories import bare_preset_text, hand_instance, paper_params, stationary_nodes
from tree_search.candidates import grow_forest

PAPER, CONSISTENT = Formulation.PAPER, Formulation.CONSISTENT
NONE, LEVEL_OFF = TerminalSet.NONE, TerminalSet.LEVEL_OFF
FIXED_WING = ModelParams(U_max=0.35, theta_max=0.35, n_v=2)
OWN_ROWS = (ALTITUDE, FLIGHT_PATH, TERMINAL_THETA, TERMINAL_ALTITUDE)


def own_rows_hold(tracks: np.ndarray, instance: PlanningInstance) -> np.ndarray:
    """Whether the planner's own altitude, flight-path and terminal rows hold, per track
    of the batch ``tracks (..., N, L+1, 5)``."""
    margins = constraint_margins(tracks, instance)
    ok = np.ones(tracks.shape[:-3], dtype=bool)
    for spec in OWN_ROWS:
        if spec not in margins:
            continue
        arr = margins[spec]
        rows = spec.row_uavs(instance)
        arr = arr if rows is None else arr[..., rows == instance.planner, :]
        ok &= np.all(arr >= -1e-9, axis=(-2, -1))
    return ok


# -- the other UAVs' rows ----------------------------------------------------------------------

def other_below_the_band(formulation: Formulation) -> PlanningInstance:
    """UAV 1 estimated at z = 65 m with D = 20 m: outside the paper's band [80, 220] m at
    t_k (one slot climbs at most 13.8 m), inside the consistent [40, 260] m."""
    p = paper_params()
    states = [[0.0, -200.0, 150.0, 0.0, 0.0], [0.0, 200.0, 65.0, 0.0, np.pi]]
    return hand_instance(p, states, stationary_nodes(p, [[0.0, 0.0]]), uav_margins=np.array([0.0, 20.0]),
                         node_margins=np.array([20.0]), formulation=formulation)


def test_altitude_rows_by_hand():
    tracks = np.zeros((2, 4, 5))
    tracks[:, :, 2] = [[150.0] * 4, [65.0, 70.0, 75.0, 250.0]]
    for formulation, band in ((PAPER, (80.0, 220.0)), (CONSISTENT, (40.0, 260.0))):
        m = constraint_margins(tracks, other_below_the_band(formulation))[ALTITUDE]
        np.testing.assert_allclose(m[0], [90.0, 90.0, 90.0])  # the planner: its own band [60, 240] in both
        np.testing.assert_allclose(m[1], np.minimum(tracks[1, 1:, 2] - band[0], band[1] - tracks[1, 1:, 2]))


@pytest.mark.parametrize("backend", ["tree-exact", "nmpc"])
def test_another_uav_outside_the_tightened_band_is_feasible_only_in_the_consistent_formulation(backend):
    paper = solve_instance(other_below_the_band(PAPER), backend).result
    consistent = solve_instance(other_below_the_band(CONSISTENT), backend).result
    assert paper.status.value == "infeasible"
    assert consistent.status.value in ("optimal", "feasible")
    assert score_plan(other_below_the_band(CONSISTENT), consistent.controls).feasible


def two_others_close(formulation: Formulation) -> PlanningInstance:
    """UAVs 1 and 2 estimated 80 m apart side by side (D = 15 m each): the paper's pair
    rule asks 130 m at l = 1, more than one slot can open; S_0 - 30 = 70 m holds."""
    p = paper_params()
    states = [[0.0, -300.0, 150.0, 0.0, 0.0], [0.0, 200.0, 150.0, 0.0, 0.0], [0.0, 280.0, 150.0, 0.0, 0.0]]
    return hand_instance(p, states, stationary_nodes(p, [[0.0, 0.0]]), uav_margins=np.array([0.0, 15.0, 15.0]),
                         node_margins=np.array([20.0]), formulation=formulation)


def test_pairs_of_two_other_uavs():
    tracks = np.repeat(two_others_close(PAPER).uav_states[:, None, :], 4, axis=1)
    for formulation, radius in ((PAPER, [115.0, 115.0, 130.0]), (CONSISTENT, [115.0, 115.0, 70.0])):
        inst = two_others_close(formulation)
        m = constraint_margins(tracks, inst)[Constraint.COLLISION]  # pairs (0, 1), (0, 2), (1, 2)
        np.testing.assert_allclose(m[:, 0], np.array([500.0, 580.0, 80.0]) - radius)
    assert solve_instance(two_others_close(PAPER), "tree-exact").result.status.value == "infeasible"
    result = solve_instance(two_others_close(CONSISTENT), "tree-exact").result
    assert result.status.value == "optimal" and score_plan(two_others_close(CONSISTENT), result.controls).feasible


# -- the terminal set ------------------------------------------------------------------------

def climbing(z0: float, terminal: TerminalSet, theta0: float = 0.0) -> PlanningInstance:
    p = FIXED_WING
    return hand_instance(p, [[0.0, -100.0, z0, theta0, 0.0]], stationary_nodes(p, [[0.0, 0.0]]), S=np.array([50.0]),
                         terminal=terminal)


def all_grid_tracks(instance: PlanningInstance) -> tuple[np.ndarray, np.ndarray]:
    grid = ControlGrid(instance.params)
    controls = grid.controls(grid.sequences())  # (K^L, L, 3)
    return controls, rollout(instance.uav_states[0], controls, instance.params.tau)[:, None]


def test_the_paper_plans_into_a_dead_end_and_the_terminal_set_refuses_it():
    """Climb at theta_max for three slots to 1 m below Z_max: the paper's rows accept the
    plan, but from where it ends every command climbs at least 2.6 m (levelling off at
    15 m/s), so no next plan exists; the terminal row refuses it."""
    plan = np.array([[[30.0, 0.35, 0.0], [30.0, 0.0, 0.0], [30.0, 0.0, 0.0]]])
    # by hand (mu = 0.35 rad/s then level): an arc of radius v / mu, then two straight slots
    rise = 30.0 / 0.35 * (1.0 - np.cos(0.35)) + 2 * 30.0 * np.sin(0.35)  # 25.770 m
    z0 = FIXED_WING.Z_max - 1.0 - rise
    assert score_plan(climbing(z0, NONE), plan).feasible
    end = rollout(climbing(z0, NONE).uav_states[0], plan[0], 1.0)[-1]
    np.testing.assert_allclose(end[2:4], [FIXED_WING.Z_max - 1.0, 0.35])
    dead_end = climbing(end[2], NONE, theta0=end[3])
    _, tracks = all_grid_tracks(dead_end)
    # no command keeps z(1) <= Z_max: the smallest climb from theta = 0.35 is levelling off
    # at 15 m/s (mu = -0.35), (15 / 0.35)(1 - cos 0.35) = 2.598 m, so the best margin is 1 - 2.598 m
    best = np.max(constraint_margins(tracks, dead_end)[ALTITUDE][..., 0, 0])
    assert best == pytest.approx(1.0 - 15.0 / 0.35 * (1.0 - np.cos(0.35)), abs=1e-9)
    refused = score_plan(climbing(z0, LEVEL_OFF), plan)
    assert not refused.feasible and {v.constraint for v in refused.violations} == {TERMINAL_ALTITUDE}


def test_terminal_margins_by_hand_and_theta_row_when_theta_is_free():
    """Paper parameters (theta free, U_max tau = 1 rad): theta_L = 1.5 breaks
    terminal_theta by 0.5 rad; z_L = 200 m at theta_L = 0.5 levels off at
    200 + 30 sinc(0.25) sin(0.25) = 207.35 m: margins 32.65 and 147.35 m."""
    p = paper_params()
    inst = hand_instance(p, [[0.0, -100.0, 150.0, 0.0, 0.0]], stationary_nodes(p, [[0.0, 0.0]]), S=np.array([50.0]), terminal=LEVEL_OFF)
    tracks = np.zeros((2, 1, 4, 5))
    tracks[..., 2] = 200.0
    tracks[0, 0, -1, 3], tracks[1, 0, -1, 3] = 1.5, 0.5
    m = constraint_margins(tracks, inst)
    np.testing.assert_allclose(m[TERMINAL_THETA][:, 0, 0], [-0.5, 0.5])
    rise = 30.0 * np.sin(0.25) / 0.25 * np.sin(0.25)
    np.testing.assert_allclose(m[TERMINAL_ALTITUDE][1, :, 0], [40.0 - rise, 140.0 + rise])
    assert TERMINAL_THETA not in constraint_margins(tracks, climbing(150.0, LEVEL_OFF))  # implied by theta_max = U_max tau
    assert TERMINAL_THETA not in constraint_margins(tracks, inst.replace(terminal=NONE))
    result = solve_instance(inst.replace(uav_states=np.array([[0.0, -100.0, 150.0, 0.9, 0.0]])), "nmpc").result
    assert result.status.value == "feasible"  # the shared checker passed it, terminal rows included


def test_the_nmpc_ends_where_it_can_level_off():
    """Climbing at theta_max 25 m below Z_max, the NMPC without a terminal set ends
    its plan just below Z_max still climbing (a dead end); with the terminal rows it ends
    inside the terminal set (its NLP rows at stage L)."""
    judge = climbing(215.0, LEVEL_OFF, theta0=0.35)
    ends = {}
    for terminal in (NONE, LEVEL_OFF):
        result = solve_instance(climbing(215.0, terminal, theta0=0.35), "nmpc").result
        assert result.status.value == "feasible"
        ends[terminal] = constraint_margins(plan_tracks(judge, result.controls), judge)[TERMINAL_ALTITUDE][:, 0]
    assert ends[NONE][0] < -1.0  # levelling off from there climbs above Z_max by more than a metre
    assert np.all(ends[LEVEL_OFF] >= 0.0)


@pytest.mark.parametrize("terminal", [NONE, LEVEL_OFF])
def test_the_terminal_set_keeps_a_next_plan(terminal):
    """Every grid plan that keeps the planner's own rows, shifted by one slot with the
    levelling slot (15 m/s, mu = -theta_L / tau) appended, keeps them at the next step
    with the level-off terminal set; without a terminal set some such plan has no
    continuation at all (every appended command breaks the band)."""
    rng = np.random.default_rng(11)
    p = FIXED_WING
    broken = 0
    for _ in range(12):
        inst = climbing(rng.uniform(p.Z_min, p.Z_max), terminal, rng.choice([-0.35, 0.0, 0.35]))
        controls, tracks = all_grid_tracks(inst)
        keep = own_rows_hold(tracks, inst)
        controls, tracks = controls[keep], tracks[keep, 0]  # (B, L, 3), (B, L+1, 5)
        if terminal is LEVEL_OFF:  # the levelling slot
            appended = np.stack([np.full(len(tracks), p.V_max / p.n_v), -tracks[:, -1, 3] / p.tau, np.zeros(len(tracks))], axis=-1)[:, None]
        else:  # any grid command
            appended = np.broadcast_to(ControlGrid(p).commands, (len(tracks),) + ControlGrid(p).commands.shape)
        A = appended.shape[1]
        shifted = np.concatenate([np.broadcast_to(controls[:, None, 1:], (len(tracks), A, p.L - 1, 3)), appended[:, :, None]], axis=2)
        successors = rollout(tracks[:, None, 1], shifted, p.tau)  # (B, A, L+1, 5) from the state after slot 1
        ok = own_rows_hold(successors[:, :, None], inst)  # the own rows read the tracks only
        broken += int(np.sum(~ok.any(axis=1)))
    if terminal is LEVEL_OFF:
        assert broken == 0
    else:
        assert broken > 0


# -- a closed loop ---------------------------------------------------------------------------

CAMERA_KEYS = ("pointing_error", "sensing_range", "node_prediction_growth", "node_predictor", "velocity_window")


@pytest.mark.parametrize("camera", [False, True], ids=["without-camera", "as-shipped"])
def test_fixed_wing_closed_loop_never_lacks_an_own_plan(tmp_path, camera):
    """fixed-wing-case1 with tree-exact: at every step the planner's own rows (band,
    theta_max, terminal set) have a plan, the truth keeps the band and the envelope, and
    without the camera model at most 5 % of the UAV-slots are infeasible (the paper's
    formulation: 70 of 180). With it (as shipped) the surveillance rows carry the margins
    of far fixes and of aging predictions, and more steps give up the surveillance or
    average-distance layer (25 of 180, seed 1), never the safety layer."""
    out = tmp_path / "run"
    text = preset_text("fixed-wing-case1")
    if not camera:
        text = "\n".join(line for line in text.splitlines() if not line.startswith(CAMERA_KEYS))
    path = tmp_path / "fixed-wing-case1.toml"
    path.write_text(text)
    assert main(["run", str(path), "--no-plots", "--dump-instances", "--quiet", "--out", str(out)]) == 0
    scenario = parse_scenario(text)
    log = SimLog.load(out / "log.npz")
    grid = ControlGrid(scenario.model)
    files = sorted((out / "instances").glob("slot*_uav*.json"))
    assert len(files) == log.slots_done * scenario.n_uavs == 180
    for path in files:
        inst = PlanningInstance.load(path)
        assert (inst.formulation, inst.terminal) == (CONSISTENT, LEVEL_OFF)
        forest = grow_forest(inst, grid, specs=tuple(s for s in OWN_ROWS if s.active(inst)))
        assert forest.leaves(inst.planner).codes.size > 0, path.name
    status = np.array(log.meta["status_names"])[log.status]
    if camera:
        assert scenario.estimation.pointing_error is not None
        assert not np.any(log.given_up[status == "infeasible"] == Layer.SAFETY.code)
    else:
        assert scenario.estimation.pointing_error is None
        assert np.sum(status == "infeasible") <= 0.05 * status.size
    z, theta = log.uav_states[..., 2], log.uav_states[..., 3]
    assert np.all((z >= scenario.model.Z_min) & (z <= scenario.model.Z_max))
    assert np.all(np.abs(theta) <= scenario.model.theta_max + 1e-9)


# -- instance files, scenarios, the command line ---------------------------------------------

def test_instance_files_carry_the_formulation_and_old_files_load(tmp_path):
    consistent = other_below_the_band(CONSISTENT)
    data = consistent.to_dict()
    assert data["formulation"] == "consistent"
    assert PlanningInstance.from_dict(data).formulation is CONSISTENT
    old = other_below_the_band(PAPER).to_dict()
    assert "formulation" not in old  # written only when not the paper's: files as before
    assert PlanningInstance.from_dict(old).formulation is PAPER
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict({**data, "formulation": "tube"})
    assert err.value.field == "formulation" and "'tube'" in str(err.value)
    level_off = climbing(150.0, LEVEL_OFF).to_dict()
    assert level_off["terminal"] == "level-off" and "terminal" not in climbing(150.0, NONE).to_dict()
    assert PlanningInstance.from_dict(level_off).terminal is LEVEL_OFF
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict({**level_off, "terminal": "loiter"})
    assert err.value.field == "terminal"


def test_scenario_key_and_command_line_override(tmp_path, capsys):
    text = bare_preset_text("paper-case1")  # ends in its [planner] table
    assert parse_scenario(text).planner.formulation is PAPER
    assert parse_scenario(text + '\nformulation = "consistent"\n').planner.formulation is CONSISTENT
    with pytest.raises(InputError) as err:
        parse_scenario(text + '\nformulation = "loose"\n')
    assert err.value.field == "planner.formulation"
    out = tmp_path / "r"
    assert parse_scenario(text + '\nterminal = "level-off"\n').planner.terminal is LEVEL_OFF
    with pytest.raises(InputError) as err:
        parse_scenario(text + '\nterminal = "loiter"\n')
    assert err.value.field == "planner.terminal"
    args = ["--slots", "1", "--no-plots", "--dump-instances", "--force", "--out", str(out)]
    assert main(["run", "paper-case1", "--formulation", "consistent", *args]) == 0
    assert "robust constraints, consistent formulation, 1 slot" in capsys.readouterr().out
    inst = PlanningInstance.load(out / "instances" / "slot0000_uav0.json")
    assert (inst.formulation, inst.terminal) == (CONSISTENT, NONE)
    assert main(["run", "fixed-wing-case1", "--formulation", "paper", "--terminal", "none", *args]) == 0
    assert "robust constraints, rolling average-distance windows of 3 slots, 1 slot" in capsys.readouterr().out
    inst = PlanningInstance.load(out / "instances" / "slot0000_uav0.json")
    assert (inst.formulation, inst.terminal) == (PAPER, NONE)
    assert main(["run", "paper-case1", "--terminal", "level-off", *args]) == 0
    assert "robust constraints, level-off terminal set, 1 slot" in capsys.readouterr().out


# -- the classifier of infeasible steps ----------------------------------------------------

def test_step_causes_name_the_row_and_whose_it_is():
    level = np.array([[[30.0, 0.0, 0.0]] * 3] * 2)  # both UAVs straight and level
    paper = step_causes(other_below_the_band(PAPER), level)
    assert {"altitude, other", "start outside its altitude band, other"} <= paper
    assert not any(tag.endswith(", own") for tag in paper)
    assert not any(tag.startswith(("altitude", "start outside")) for tag in step_causes(other_below_the_band(CONSISTENT), level))
    pair = step_causes(two_others_close(PAPER), np.array([[[30.0, 0.0, 0.0]] * 3] * 3))
    assert "collision, two others" in pair and "collision, with planner" not in pair


def test_run_causes_counts_the_dumped_steps(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "paper-case1", "--backend", "tree-exact", "--slots", "6", "--no-plots", "--dump-instances", "--quiet", "--out", str(out)]) == 0
    causes = run_causes(out, nominal=True)
    log = SimLog.load(out / "log.npz")
    infeasible = int(np.sum(np.array(log.meta["status_names"])[log.status] == "infeasible"))
    assert causes.uav_slots == 12 and causes.infeasible == infeasible > 0
    assert all(0 < n <= infeasible for n in causes.counts.values())
    assert causes.lines()[0] == f"run: {infeasible} of 12 UAV-slots infeasible"
    rows = shifted_snr(out)
    assert rows and all(names_at(log, r.slot, r.uav) == ("infeasible", "optimal") for r in rows)
    for r in rows:  # with the previous estimates, the shifted plan's t_k+1 is the planned one
        assert abs(r.old_estimates - r.planned) < 1e-6 and r.miss_m >= 0


def names_at(log, k, i):
    names = log.meta["status_names"]
    return names[log.status[k, i]], names[log.status[k - 1, i]]
