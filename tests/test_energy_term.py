"""The energy term of the objective (docs/model.md section 15) and the slot-input record.

The scorer's J with ``[energy] weight`` > 0 is checked against J without it minus the
weight times the energies computed by :mod:`covert_nmpc.model.energy` slot by slot from
the rollout (written here, not with the term's code); tree-exact must return the
enumeration's optimum bit for bit with the term on; the NLP's surrogate must equal the
scorer on plans where the power stays above the clip's band; and the NLP's parameter
blocks are namespaced per spec and refuse a duplicate.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.model import ControlGrid, PlanningInstance, score_plan
from covert_nmpc.model.energy import NLP_POWER_BAND_W, EnergyParams, power, slot_energy, speed_step_energy
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs import ENERGY
from covert_nmpc.model.specs import registry as specs
from covert_nmpc.model.specs.objective import ObjectiveTerm
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcNlp, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import DuplicateBlock, ParamLayout, instance_values
from covert_nmpc.nmpc.warm_start import initial_vector
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation
from tests.support.factories import paper_params, random_instance
from tree_search import solve_brute, solve_exact, solve_paper

WEIGHT = 2e-4  # 1/J: a few kJ per slot weigh about as much as the disguise


def with_energy(inst: PlanningInstance, weight: float = WEIGHT, credit: float = 1.0, prev=None) -> PlanningInstance:
    return inst.replace(energy=EnergyParams(weight=weight, terminal_credit=credit), prev_speeds=prev)


def energy_by_hand(inst: PlanningInstance, controls: np.ndarray, credit: float) -> np.ndarray:
    """Per UAV: sum over the slots of E_slot + E_step - credit (m g dz + m (v^2 - v_prev^2) / 2),
    slot by slot in plain loops."""
    p, e = inst.params, inst.energy
    tracks = plan_tracks(inst, controls)
    out = np.zeros(inst.n_uavs)
    for h in range(inst.n_uavs):
        prev = np.nan if inst.prev_speeds is None else inst.prev_speeds[h]
        for l in range(p.L):
            v, mu, phi = controls[h, l]
            spent = float(slot_energy(tracks[h, l, 3], v, mu, phi, p.tau, e, p.g))
            if not np.isnan(prev):
                spent += max(0.0, 0.5 * e.mass * (v * v - prev * prev))
            v_prev = v if np.isnan(prev) else prev
            gain = e.mass * p.g * (tracks[h, l + 1, 2] - tracks[h, l, 2]) + 0.5 * e.mass * (v * v - v_prev * v_prev)
            out[h] += spent - credit * gain
            prev = v
    return out


@pytest.mark.parametrize("credit", [0.0, 1.0])
@pytest.mark.parametrize("known", [False, True])
def test_scorer_J_is_the_paper_s_less_the_weighted_energy(credit, known):
    rng = np.random.default_rng(3)
    plain = random_instance(rng, 2, 2, paper_params(L=3))
    grid = ControlGrid(plain.params)
    inst = with_energy(plain, credit=credit, prev=np.array([15.0, np.nan]) if known else None)
    for _ in range(4):
        controls = grid.controls(rng.integers(0, grid.size, size=(2, 3)))
        by_hand = energy_by_hand(inst, controls, credit)
        score = score_plan(inst, controls)
        assert score.objective == pytest.approx(score_plan(plain, controls).objective - WEIGHT * by_hand.sum(), rel=1e-12, abs=1e-9)
        np.testing.assert_allclose(score.shares, score_plan(plain, controls).shares - WEIGHT * by_hand, rtol=1e-12, atol=1e-9)


def test_without_credit_the_term_is_the_energy_of_the_energy_model():
    rng = np.random.default_rng(5)
    inst = with_energy(random_instance(rng, 2, 1, paper_params(L=3)), credit=0.0, prev=np.array([20.0, 25.0])).replace(weights=np.zeros(2))
    grid = ControlGrid(inst.params)
    controls = grid.controls(rng.integers(0, grid.size, size=(2, 3)))
    tracks = plan_tracks(inst, controls)
    p = inst.params
    slots = slot_energy(tracks[:, :-1, 3], controls[..., 0], controls[..., 1], controls[..., 2], p.tau, inst.energy, p.g).sum(axis=1)
    steps = speed_step_energy(controls[..., 0], np.concatenate([inst.prev_speeds[:, None], controls[:, :-1, 0]], axis=1), inst.energy.mass).sum(axis=1)
    assert score_plan(inst, controls).objective == pytest.approx(-WEIGHT * float(np.sum(slots + steps)), rel=1e-12)


def test_weight_zero_leaves_the_paper_s_objective_and_nlp():
    rng = np.random.default_rng(2)
    plain = random_instance(rng, 2, 2, paper_params(L=2))
    off = plain.replace(energy=EnergyParams(weight=0.0), prev_speeds=np.array([20.0, 20.0]))
    assert not ENERGY.active(off)
    assert ProblemShape.of(off) == ProblemShape.of(plain)
    grid = ControlGrid(plain.params)
    controls = grid.controls(rng.integers(0, grid.size, size=(2, 2)))
    assert score_plan(off, controls).objective == score_plan(plain, controls).objective


@pytest.mark.parametrize("seed", range(5))
def test_tree_exact_equals_enumeration_with_the_energy_term(seed):
    rng = np.random.default_rng(seed)
    plain = random_instance(rng, 2, 1 + seed % 2, paper_params(L=2), robust=seed % 2 == 0)
    inst = with_energy(plain, weight=[5e-4, 2e-3, 5e-3][seed % 3], credit=[1.0, 0.0, 0.5][seed % 3], prev=np.array([15.0, np.nan]) if seed % 2 else None)
    exact, brute = solve_exact(inst), solve_brute(inst)
    assert exact.status == brute.status
    if exact.status.ok:
        np.testing.assert_array_equal(exact.sequences, brute.sequences)
        assert exact.objective == brute.objective == score_plan(inst, exact.controls).objective


def test_a_heavy_weight_moves_the_tree_search_to_cheaper_plans():
    cheaper = 0
    for seed in range(6):
        plain = random_instance(np.random.default_rng(seed), 2, 1, paper_params(L=2))
        base, costly = solve_exact(plain), solve_exact(with_energy(plain, weight=1e-2, credit=0.0))
        if base.status.ok and costly.status.ok and not np.array_equal(base.sequences, costly.sequences):
            inst = with_energy(plain, credit=0.0)
            assert energy_by_hand(inst, costly.controls, 0.0).sum() < energy_by_hand(inst, base.controls, 0.0).sum()
            cheaper += 1
    assert cheaper >= 2


def positive_power_plan(rng, inst: PlanningInstance) -> np.ndarray:
    """Commands whose power stays above the NLP's clip band all slot long (climbs and
    turns, speeds that change by more than the step band)."""
    n, L = inst.n_uavs, inst.L
    while True:
        controls = np.stack([rng.uniform([15.0, 0.0, -0.4], [30.0, 0.08, 0.4], (L, 3)) for _ in range(n)])
        tracks = plan_tracks(inst, controls)
        t = np.linspace(0.0, inst.params.tau, 201)[:, None, None]
        P = power(t, tracks[None, :, :-1, 3], controls[..., 0], controls[..., 1], controls[..., 2], inst.energy, inst.params.g)
        if P.min() > 2 * NLP_POWER_BAND_W and np.all(np.abs(np.diff(controls[..., 0], axis=1)) > 1.0):
            return controls


@pytest.mark.parametrize("stagewise", [False, True])
def test_the_nlp_energy_equals_the_scorer_where_the_power_is_positive(stagewise):
    rng = np.random.default_rng(8)
    plain = random_instance(rng, 2, 2, paper_params(L=4))
    inst = with_energy(plain, credit=0.7, prev=np.array([18.0, np.nan])).replace(weights=np.zeros(2))  # the energy term alone
    problem = build_problem(ProblemShape.of(inst), NmpcOptions(), stagewise)
    f = ca.Function("f", [problem.w, problem.p], [problem.f])
    for _ in range(3):
        controls = positive_power_plan(rng, inst)
        nlp = -float(f(initial_vector(problem.variables, inst, controls), problem.parameters.pack(instance_values(inst, False))))
        assert nlp == pytest.approx(score_plan(inst, controls).objective, rel=1e-9)


def test_the_nlp_with_both_terms_tends_to_the_scorer():
    rng = np.random.default_rng(9)
    inst = with_energy(random_instance(rng, 2, 2, paper_params(L=3)), prev=np.array([20.0, 20.0]))
    options = NmpcOptions(nlp=NmpcNlp(eps=1e-7, eps_angle=1e-8, softening=0.0))
    problem = build_problem(ProblemShape.of(inst), options, stagewise=False)
    f = ca.Function("f", [problem.w, problem.p], [problem.f])
    controls = positive_power_plan(rng, inst)
    nlp = -float(f(initial_vector(problem.variables, inst, controls), problem.parameters.pack(instance_values(inst, False))))
    assert nlp == pytest.approx(score_plan(inst, controls).objective, rel=1e-6)


def test_nlp_blocks_are_named_per_spec_and_the_energy_blocks_only_with_the_term():
    inst = random_instance(np.random.default_rng(1), 2, 2, paper_params(L=2))
    names = [name for name, _ in ParamLayout(ProblemShape.of(inst), False).blocks]
    assert names[:2] == ["x0", "q"] and names[-2:] == ["tau", "g"]
    assert {"snr.gain", "collision.coll_r2", "disguise.weight", "disguise.kappa"} <= set(names)
    assert not any(name.startswith("energy.") for name in names)
    on = ParamLayout(ProblemShape.of(with_energy(inst)), True)
    assert {"energy.c1", "energy.prev_speed", "energy.has_prev", "disguise.sign"} <= {name for name, _ in on.blocks}


class _Twice(ObjectiveTerm):
    name = "twice"

    def nlp_blocks(self, shape, signs):
        return (("w", ()), ("w", ()))


def test_a_duplicate_block_is_refused_when_the_layout_is_built(monkeypatch):
    monkeypatch.setattr(specs, "OBJECTIVE_TERMS", specs.OBJECTIVE_TERMS + (_Twice(),))
    shape = ProblemShape.of(random_instance(np.random.default_rng(1), 2, 1, paper_params(L=2)))
    with pytest.raises(DuplicateBlock, match="twice.w"):
        ParamLayout(shape, False).blocks
    with pytest.raises(DuplicateBlock):
        build_problem(shape, NmpcOptions(), stagewise=False)


def test_instance_files_carry_the_previous_speeds_and_the_energy_and_old_files_still_read():
    inst = random_instance(np.random.default_rng(4), 3, 1, paper_params(L=2))
    data = inst.to_dict()
    assert "energy" not in data and all("prev_speed" not in u for u in data["uavs"])
    back = PlanningInstance.from_dict(data)
    assert back.prev_speeds is None and back.energy is None
    on = with_energy(inst, prev=np.array([17.5, np.nan, 22.0]))
    again = PlanningInstance.from_dict(on.to_dict())
    np.testing.assert_array_equal(again.prev_speeds, on.prev_speeds)
    assert again.energy == on.energy
    bad = on.to_dict()
    bad["uavs"][0]["prev_speed"] = -3.0
    with pytest.raises(InputError, match="prev_speed"):
        PlanningInstance.from_dict(bad)
    bad = on.to_dict()
    bad["energy"]["weight"] = -1.0
    with pytest.raises(InputError, match="weight"):
        PlanningInstance.from_dict(bad)


def test_energy_weight_and_credit_are_checked():
    with pytest.raises(InputError, match="weight"):
        EnergyParams(weight=-1e-3)
    with pytest.raises(InputError, match="terminal_credit"):
        EnergyParams(terminal_credit=1.5)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["tree-exact", "nmpc"])
def test_a_positive_weight_lowers_the_flown_energy_at_zero_truth_violations(backend):
    """fixed-wing-case1 in closed loop (20 slots; the NMPC's 10, which take it a minute):
    weight 1e-3 / J against the paper's objective (the numbers:
    comparisons/benchmarks/bench_energy_weight.py; nmpc over 10 slots: 20.0 kJ -> 7.6 kJ)."""
    base = load_scenario("fixed-wing-case1").with_backend(backend)  # default budgets: independent of the load
    base = replace(base, run=replace(base.run, slots=10 if backend == "nmpc" else 20))
    paper, saving = (compute_metrics(Simulation(replace(base, energy=replace(base.energy, weight=w))).run()) for w in (0.0, 1e-3))
    assert paper.truth_violations == 0 and saving.truth_violations == 0
    flown = [sum(u.energy.joules for u in m.per_uav) for m in (paper, saving)]
    assert flown[1] < 0.9 * flown[0]


def test_tree_paper_scores_its_plan_with_the_energy_term():
    inst = with_energy(random_instance(np.random.default_rng(6), 2, 2, paper_params(L=2)), weight=1e-3, prev=np.array([20.0, 25.0]))
    result = solve_paper(inst)
    assert result.status.ok
    assert result.objective == score_plan(inst, result.controls).objective


def test_in_closed_loop_the_planner_knows_its_own_previous_command_speed():
    s = load_scenario("fixed-wing-case1").with_backend("tree-paper")
    s = replace(s, run=replace(s.run, slots=2), energy=replace(s.energy, weight=1e-3))
    records = []
    sim = Simulation(s)
    log = sim.run(on_slot=records.append)
    first, second = records
    assert all(inst.prev_speeds is not None and np.all(np.isnan(inst.prev_speeds)) for inst in first.instances)
    for inst, i in zip(second.instances, second.planners):
        assert inst.energy == s.energy
        assert inst.prev_speeds[inst.planner] == log.commands[0, i, 0]
        others = [h for h in range(inst.n_uavs) if h != inst.planner]
        np.testing.assert_array_equal(inst.prev_speeds[others], log.plans[0, i, [inst.meta["uav_ids"][h] for h in others], 0, 0])
