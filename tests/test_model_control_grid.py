"""The control grid (14) and its index order (docs/model.md section 6, docs/instances.md)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covert_nmpc.model import ControlGrid, ModelParams

PAPER = ControlGrid(ModelParams())


def lexicographic_commands(p: ModelParams) -> list[list[float]]:
    """(14) in the order of docs/model.md section 6, by nested loops (s_phi fastest)."""
    out = []
    for s_v in range(1, p.n_v + 1):
        for s_mu in range(-p.n_mu, p.n_mu + 1):
            for s_phi in range(-p.n_phi, p.n_phi + 1):
                out.append([s_v * p.V_max / p.n_v, s_mu * p.U_max / p.n_mu, s_phi * p.Phi_max / p.n_phi])
    return out


@pytest.mark.parametrize("n_v,n_mu,n_phi", [(1, 1, 1), (2, 1, 3), (3, 2, 1), (1, 3, 2)])
def test_size_and_order(n_v: int, n_mu: int, n_phi: int) -> None:
    p = ModelParams(n_v=n_v, n_mu=n_mu, n_phi=n_phi)
    grid = ControlGrid(p)
    expected = lexicographic_commands(p)
    assert grid.size == n_v * (2 * n_mu + 1) * (2 * n_phi + 1) == len(expected)
    np.testing.assert_allclose(grid.commands, expected, rtol=1e-15)
    np.testing.assert_allclose(grid.commands[0], [p.V_max / n_v, -p.U_max, -p.Phi_max], rtol=1e-15)
    np.testing.assert_allclose(grid.commands[-1], [p.V_max, p.U_max, p.Phi_max], rtol=1e-15)
    np.testing.assert_allclose(grid.lower, grid.commands.min(axis=0))
    np.testing.assert_allclose(grid.upper, grid.commands.max(axis=0))
    k = 0
    for s_v in range(1, n_v + 1):
        for s_mu in range(-n_mu, n_mu + 1):
            for s_phi in range(-n_phi, n_phi + 1):
                assert grid.index(s_v, s_mu, s_phi) == k, f"index{(s_v, s_mu, s_phi)} != {k}"
                k += 1


def test_paper_grid_has_9_commands_and_729_sequences() -> None:
    assert PAPER.size == 9
    assert PAPER.sequences().shape == (729, 3)


@pytest.mark.parametrize(
    "k,command",
    [(0, [30, -1, -0.5]), (8, [30, 1, 0.5]), (4, [30, 0, 0]), (1, [30, -1, 0]), (3, [30, 0, -0.5]), (7, [30, 1, 0])],
)
def test_instance_md_example_indices(k: int, command: list[float]) -> None:
    np.testing.assert_allclose(PAPER.commands[k], command, err_msg=f"command {k}")


def test_instance_md_example_sequence_controls() -> None:
    # the sequence [0, 8, 4] in the order of docs/model.md section 6
    np.testing.assert_allclose(PAPER.controls(np.array([0, 8, 4])), [[30, -1, -0.5], [30, 1, 0.5], [30, 0, 0]])


def test_commands_are_read_only() -> None:
    with pytest.raises(ValueError):
        PAPER.commands[0, 0] = 1.0


@pytest.mark.parametrize("coords", [(0, 0, 0), (2, 0, 0), (1, 2, 0), (1, 0, -2)])
def test_index_out_of_range(coords: tuple[int, int, int]) -> None:
    with pytest.raises(ValueError, match="out of range"):
        PAPER.index(*coords)


@pytest.mark.parametrize("L", [1, 2, 3])
def test_sequences_in_code_order(L: int) -> None:
    grid = ControlGrid(ModelParams(n_phi=2, L=L))
    seqs = grid.sequences()
    expected = np.array(list(itertools.product(range(grid.size), repeat=L)))
    np.testing.assert_array_equal(seqs, expected)
    np.testing.assert_array_equal(grid.encode(seqs), np.arange(grid.size**L))
    assert grid.sequences(2).shape == (grid.size**2, 2)


def test_code_formula_k1_most_significant() -> None:
    assert int(PAPER.encode(np.array([2, 0, 5]))) == 2 * 81 + 0 * 9 + 5
    np.testing.assert_array_equal(PAPER.decode(np.array(2 * 81 + 5)), [2, 0, 5])


@settings(max_examples=60, deadline=None)
@given(
    n=st.tuples(st.integers(1, 3), st.integers(1, 3), st.integers(1, 3)),
    L=st.integers(1, 5),
    data=st.data(),
)
def test_encode_decode_round_trip(n: tuple[int, int, int], L: int, data) -> None:
    grid = ControlGrid(ModelParams(n_v=n[0], n_mu=n[1], n_phi=n[2], L=L))
    seq = np.array(data.draw(st.lists(st.integers(0, grid.size - 1), min_size=L, max_size=L)))
    code = grid.encode(seq)
    assert 0 <= int(code) < grid.size**L
    np.testing.assert_array_equal(grid.decode(code), seq)
    codes = np.array(data.draw(st.lists(st.integers(0, grid.size**L - 1), min_size=1, max_size=6)))
    np.testing.assert_array_equal(grid.encode(grid.decode(codes)), codes)


def test_controls_batch_shape() -> None:
    seqs = np.array([[[0, 8, 4], [7, 6, 5]]])
    out = PAPER.controls(seqs)
    assert out.shape == (1, 2, 3, 3)
    np.testing.assert_allclose(out[0, 1, 0], PAPER.commands[7])


def nearest_by_rounding(p: ModelParams, u: np.ndarray) -> int:
    """Nearest grid command per axis (the grid is a product, each axis scaled by its step)."""
    s_v = int(np.clip(np.rint(u[0] / (p.V_max / p.n_v)), 1, p.n_v))
    s_mu = int(np.clip(np.rint(u[1] / (p.U_max / p.n_mu)), -p.n_mu, p.n_mu))
    s_phi = int(np.clip(np.rint(u[2] / (p.Phi_max / p.n_phi)), -p.n_phi, p.n_phi))
    return ControlGrid(p).index(s_v, s_mu, s_phi)


def test_project_grid_commands_onto_themselves() -> None:
    grid = ControlGrid(ModelParams(n_v=2, n_mu=2, n_phi=3))
    rng = np.random.default_rng(0)
    noisy = grid.commands + rng.uniform(-0.2, 0.2, grid.commands.shape) * np.array([15.0, 0.5, 0.5 / 3])
    np.testing.assert_array_equal(grid.project(grid.commands[None]), np.arange(grid.size)[None])
    np.testing.assert_array_equal(grid.project(noisy[None]), np.arange(grid.size)[None])


@settings(max_examples=80, deadline=None)
@given(
    n=st.tuples(st.integers(1, 3), st.integers(1, 3), st.integers(1, 3)),
    u=st.tuples(st.floats(1.0, 40.0), st.floats(-1.5, 1.5), st.floats(-0.7, 0.7)),
)
def test_project_picks_the_nearest(n: tuple[int, int, int], u: tuple[float, float, float]) -> None:
    p = ModelParams(n_v=n[0], n_mu=n[1], n_phi=n[2])
    grid = ControlGrid(p)
    got = int(grid.project(np.array([u]))[0])
    want = nearest_by_rounding(p, np.array(u))
    if got != want:  # only a tie (a point half-way between two levels) may differ
        scale = np.array([p.V_max / p.n_v, p.U_max / p.n_mu, p.Phi_max / p.n_phi])
        dist = lambda k: float(np.sum(((np.array(u) - grid.commands[k]) / scale) ** 2))  # noqa: E731
        assert dist(got) == pytest.approx(dist(want), abs=1e-12), f"project({u}) = {grid.commands[got]}, nearest {grid.commands[want]}"


def test_project_shape() -> None:
    controls = np.tile([29.0, 0.1, -0.45], (2, 3, 1))
    out = PAPER.project(controls)
    assert out.shape == (2, 3)
    assert np.all(out == PAPER.index(1, 0, -1))
