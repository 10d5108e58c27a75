"""A second objective term is one module plus registration: a climb-energy penalty
registered next to the disguise term flows through the shared scorer, the tree search,
the brute-force reference and the NLP, with no other change.

The penalty is -c sum_l |z_h(l) - z_h(l-1)| per UAV (c = CLIMB_WEIGHT), checked against
a hand computation from the tracks; the tree search must return the enumeration's
optimum bit for bit with it (the accumulation goes through the term), and the optimum
must move (the term is really in the search).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.model import ControlGrid, score_plan
from covert_nmpc.model.specs import registry as specs
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs.objective import ObjectiveTerm
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcNlp, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.warm_start import initial_vector
from tests.support.factories import paper_params, random_instance
from tests.test_model_disguise import reference_J
from tree_search import solve_brute, solve_exact

CLIMB_WEIGHT = 2.0


class Climb(ObjectiveTerm):
    """-c |z(l) - z(l-1)| per slot and UAV (an energy penalty on climbing and sinking)."""

    name = "climb"

    def weights(self, instance):
        return np.full(instance.n_uavs, CLIMB_WEIGHT)

    def part(self, slot, instance):
        return -np.abs(slot.after.states[..., 2] - slot.before.states[..., 2])

    def nlp_blocks(self, shape, signs):
        return (("climb_w", (shape.n_uavs,)),)

    def nlp_values(self, instance, signs):
        return {"climb_w": self.weights(instance)}

    def nlp_stage(self, slot, P, surrogate):
        total = 0
        for h in range(len(slot.positions_before)):
            dz = slot.positions_after[h][2] - slot.positions_before[h][2]
            total = total - P.get("climb_w", h) * ca.sqrt(dz * dz + surrogate.eps**2)
        return total


@pytest.fixture
def with_climb(monkeypatch):
    monkeypatch.setattr(specs, "OBJECTIVE_TERMS", specs.OBJECTIVE_TERMS + (Climb(),))


def hand_J(instance, controls) -> float:
    """The disguise J by the plain loops of tests/test_model_disguise.py (written from
    docs/model.md section 4, not the model's code) plus the climb penalty summed by hand
    from the tracks."""
    tracks = plan_tracks(instance, controls)
    p = instance.params
    disguise = reference_J(tracks, instance.node_trajectories, instance.objective_weights, p.kappa, p.fading)
    climb = -CLIMB_WEIGHT * float(np.sum(np.abs(np.diff(tracks[:, :, 2], axis=1))))
    return disguise + climb


def test_scorer_adds_the_registered_term(with_climb):
    rng = np.random.default_rng(1)
    inst = random_instance(rng, 2, 2, paper_params(L=2))
    grid = ControlGrid(inst.params)
    for _ in range(5):
        controls = grid.controls(rng.integers(0, grid.size, size=(2, 2)))
        assert score_plan(inst, controls).objective == pytest.approx(hand_J(inst, controls), rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_tree_search_sums_the_new_term_as_the_model(with_climb, seed):
    inst = random_instance(np.random.default_rng(seed), 2, 1 + seed % 3, paper_params(L=2), robust=seed % 2 == 0)
    exact, brute = solve_exact(inst), solve_brute(inst)
    assert exact.status == brute.status
    if exact.status.ok:
        np.testing.assert_array_equal(exact.sequences, brute.sequences)
        assert exact.objective == brute.objective == score_plan(inst, exact.controls).objective
        assert exact.objective == pytest.approx(hand_J(inst, exact.controls), rel=1e-12, abs=1e-9)


def test_the_new_term_moves_the_optimum(monkeypatch):
    moved = 0
    for seed in range(6):
        inst = random_instance(np.random.default_rng(seed), 2, 2, paper_params(L=2))
        plain = solve_exact(inst)
        with monkeypatch.context() as m:
            m.setattr(specs, "OBJECTIVE_TERMS", specs.OBJECTIVE_TERMS + (Climb(),))
            climbing = solve_exact(inst)
        if plain.status.ok and climbing.status.ok and not np.array_equal(plain.sequences, climbing.sequences):
            moved += 1
            assert np.sum(np.abs(np.diff(plan_tracks(inst, climbing.controls)[:, :, 2], axis=1))) < np.sum(np.abs(np.diff(plan_tracks(inst, plain.controls)[:, :, 2], axis=1)))
    assert moved >= 2


def test_the_nlp_maximises_the_new_term_too(with_climb):
    rng = np.random.default_rng(4)
    inst = random_instance(rng, 2, 2)
    grid = ControlGrid(inst.params)
    controls = rng.uniform(grid.lower, grid.upper, size=(2, inst.L, 3))
    options = NmpcOptions(nlp=NmpcNlp(eps=1e-7, eps_angle=1e-8, softening=0.0))
    problem = build_problem(ProblemShape.of(inst), options, stagewise=False)
    f = ca.Function("f", [problem.w, problem.p], [problem.f])
    surrogate = -float(f(initial_vector(problem.variables, inst, controls), problem.parameters.pack(instance_values(inst, False))))
    assert surrogate == pytest.approx(hand_J(inst, controls), rel=1e-6)
