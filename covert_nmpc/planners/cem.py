"""The sampling search: the cross-entropy method over the continuous command box.

One search looks for the whole team's plan, N UAVs x L slots x (v, mu, phi), in the box
of docs/model.md section 6 (the hull of the grid (14)). Each of a fixed number of
iterations draws a fixed number of plans from a Gaussian per command (mean and spread
per UAV, slot and component), clipped to the box, and scores every one with the shared
model's batch rollout, the exact J of (13) and the margins of every active constraint
spec (:func:`~covert_nmpc.model.plan.score_batch`: whatever rows a spec adds are judged
as the shared checker judges them). Plans are ranked as the fallback rule ranks them
(:func:`~covert_nmpc.model.constraints.lexicographic_best`): least violation of the
safety layer, then of surveillance, then of the average distance, then the largest J.
The best ``elites`` refit the distribution (mean and spread, smoothed with the previous
ones) and join the next iteration's population, so the best plan found is never lost
("elites first"). The draws are coloured along the horizon (``colour``: power spectrum
1/f^beta, beta = 1 by default, as in the improved CEM of Pinneri et al., 2020): a
command sequence that turns for several slots is as likely as one that zigzags, which
white noise in N x L x 3 dimensions rarely draws.

**Work is deterministic**: samples x iterations plans are scored, whatever the machine
and its load; no clock enters.

**[choice] Randomness and the team.** Every UAV plans the team's plan by itself. The
draws come from a generator seeded with the run's seed and the slot only
(:func:`search_rng`), never the UAV's index, so every UAV of a slot draws the same
standard normals, and the first distribution is by default (``centre = shared``) the
same for every UAV too: straight level flight at full speed with the box's spread. What
differs between the UAVs' searches is then their estimates and their given starts
(``with_starts``: the shifted previous plan and a seed join the first population, so a
start is never lost; false: the search depends on the seed, the slot and the estimates
only). ``centre = starts`` centres the first distribution on the best given start
instead: a narrower, local search (measured worse at L = 10, docs/nmpc.md).
**[choice] Near-equal maxima** (the same layer violations, J within ``tie_tol`` of
the best, relative to 1 or to the best) are broken by draw order: the plan drawn
first (iteration, then index in the iteration's draws; the given starts after every
draw) wins, a rule that depends on the shared draws only, not on which UAV plans.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError, enum_value, require_integer
from covert_nmpc.model import ControlGrid, PlanningInstance, ViolationWeights
from covert_nmpc.model.constraints import LEXICOGRAPHIC_TOL, lexicographic_best
from covert_nmpc.model.plan import score_batch
from covert_nmpc.planners.budget import ProblemSize, plan_score_bytes, score_chunk

#: The stream of the run's seeds that the sampling search draws from (the estimators
#: use stream 1: :mod:`covert_nmpc.sim.simulator`).
SEARCH_STREAM = 19
#: Key of the given starts in the draw order: after every draw of any iteration.
START_KEY = 1 << 40


def _check_fraction(value: object, name: str, low: float, high: float, low_open: bool) -> None:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and bool(np.isfinite(value))
    if ok:
        number = float(value)  # type: ignore[arg-type]  # a checked int or float
        ok = (number > low if low_open else number >= low) and number <= high
    if not ok:
        raise InputError(name, f"must be a number in {'(' if low_open else '['}{low:g}, {high:g}], got {value!r}")


class CemCentre(enum.Enum):
    """Where the first distribution of the cross-entropy search is centred."""

    SHARED = "shared"  #: straight level flight at full speed: the same for every UAV of the team
    STARTS = "starts"  #: the best given start by the fallback rule (straight flight without one)


@dataclass(frozen=True)
class CemOptions:
    """The cross-entropy search's settings (a fixed amount of work per plan)."""

    samples: int = option(256, "plans drawn per iteration (each the whole team's N x L x 3 commands)", "plans")
    iterations: int = option(8, "iterations of the cross-entropy method (fixed: the work is samples x iterations scored plans)", "iterations")
    elites: int = option(16, "best plans by the fallback rule kept per iteration: they refit the distribution and join the next population", "plans")
    smoothing: float = option(0.7, "weight of the elites' mean and spread in each update, in (0, 1] (1: replace the previous ones)")
    init_spread: float = option(0.5, "first standard deviation of every command, as a fraction of its box half-width")
    min_spread: float = option(0.02, "least standard deviation of every command, as a fraction of its box half-width")
    tie_tol: float = option(1e-3, "near-equal maxima: same layer violations and J within this of the best (relative to 1 or to it); the plan drawn first wins")
    colour: float = option(
        1.0, "exponent beta of the draws' power spectrum along the horizon, 1/f^beta, in [0, 4] (0: white noise, independent slots; 2: smooth command sequences)"
    )
    centre: CemCentre = option(
        CemCentre.SHARED, "centre of the first distribution: shared (straight level flight at full speed, the same for every UAV) or starts (the best given start)"
    )
    with_starts: bool = option(True, "the given starts (shifted previous plan, seed) join the first population (a start is then never lost); false: only the draws count")

    def __post_init__(self) -> None:
        require_integer(self.samples, "samples", 1)
        require_integer(self.iterations, "iterations", 1)
        require_integer(self.elites, "elites", 1)
        if self.elites > self.samples:
            raise InputError("elites", f"must be at most samples = {self.samples}, got {self.elites}")
        _check_fraction(self.smoothing, "smoothing", 0.0, 1.0, True)
        _check_fraction(self.init_spread, "init_spread", 0.0, 10.0, True)
        _check_fraction(self.min_spread, "min_spread", 0.0, 10.0, False)
        _check_fraction(self.tie_tol, "tie_tol", 0.0, 1.0, False)
        _check_fraction(self.colour, "colour", 0.0, 4.0, False)
        object.__setattr__(self, "centre", enum_value(self.centre, CemCentre, "centre"))
        if not isinstance(self.with_starts, bool):
            raise InputError("with_starts", f"must be true or false, got {self.with_starts!r}")


@dataclass(frozen=True)
class CemResult:
    """The final elites of one search, best first (the first is the search's plan).

    ``controls (E, N, L, 3)``, their exact ``objective (E,)``, ``feasible (E,)``,
    layered violations ``layers (E, len(Layer))`` and draw ``keys (E,)``; ``scored``:
    plans scored in all (the work)."""

    controls: np.ndarray
    objective: np.ndarray
    feasible: np.ndarray
    layers: np.ndarray
    keys: np.ndarray
    scored: int

    @property
    def best(self) -> np.ndarray:
        return self.controls[0]


def search_rng(seed: int, instance: PlanningInstance) -> np.random.Generator:
    """The generator of one search: the run's ``seed`` and the instance's slot
    (``meta["slot"]``, 0 when it has none) only, the same for every UAV of the team."""
    return np.random.default_rng([int(seed), SEARCH_STREAM, int(instance.meta.get("slot", 0))])


def lexicographic_ranking(layers: np.ndarray, J: np.ndarray, count: int, j_tol: float = LEXICOGRAPHIC_TOL) -> np.ndarray:
    """Indices of the ``count`` best candidates by the fallback rule, best first: the
    :func:`~covert_nmpc.model.constraints.lexicographic_best` of the candidates, then of
    the others, and so on (ties to the first in the given order)."""
    left = np.arange(len(J))
    out = []
    for _ in range(min(count, len(J))):
        pick = lexicographic_best(layers[left], J[left], j_tol=j_tol)
        out.append(left[pick])
        left = np.delete(left, pick)
    return np.array(out, dtype=np.int64)


def half_width(instance: PlanningInstance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The box's lower and upper corners and half-widths ``(3,)`` (docs/model.md section 6)."""
    grid = ControlGrid(instance.params)
    return grid.lower, grid.upper, (grid.upper - grid.lower) / 2


def cem_estimate(size: ProblemSize, options: CemOptions) -> tuple[int, float]:
    """Peak memory (bytes) and operations of one :func:`cem_search`."""
    population = options.samples + options.elites + 4
    held = 8 * population * size.n_uavs * size.L * 3 * 3  # draws, clipped plans, elites
    work = min(population, score_chunk(size)) * plan_score_bytes(size)
    return held + work, float(options.iterations * population * plan_score_bytes(size) / 8)


def coloured_normals(rng: np.random.Generator, shape: tuple[int, ...], beta: float) -> np.ndarray:
    """Standard normals of ``shape`` (slots on axis -2) whose power spectrum along the
    slots falls as 1/f^beta (beta 0: ``rng.standard_normal(shape)`` itself, the same
    draws). White noise over 2L slots is filtered in the frequency domain and its first
    L slots kept (so the first and last slots are not tied by the FFT's periodicity), and
    scaled to unit variance per slot."""
    L = shape[-2]
    if beta == 0.0 or L < 2:
        return rng.standard_normal(shape)
    white = rng.standard_normal(shape[:-2] + (2 * L, shape[-1]))
    return np.einsum("ts,...sc->...tc", colour_filter(L, beta), white)


def colour_filter(L: int, beta: float) -> np.ndarray:
    """``(L, 2L)``: the first L rows of the circulant filter of gain f^(-beta/2) over 2L
    slots (the lowest nonzero frequency's gain at f = 0), rows scaled to unit norm."""
    n = 2 * L
    freq = np.fft.rfftfreq(n)
    gain = np.maximum(freq, freq[1]) ** (-beta / 2)
    rows = np.fft.irfft(np.fft.rfft(np.eye(n), axis=0) * gain[:, None], n=n, axis=0)[:L]
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def cem_search(
    instance: PlanningInstance,
    options: CemOptions,
    rng: np.random.Generator,
    starts: Sequence[np.ndarray] = (),
    weights: ViolationWeights = ViolationWeights(),
) -> CemResult:
    """Run the cross-entropy method on ``instance`` (see the module's docstring).

    ``starts``: plans ``(N, L, 3)`` in the box that join the first population when
    ``options.with_starts``; with ``options.centre`` STARTS their best by the fallback
    rule centres the first distribution.
    """
    n, L = instance.n_uavs, instance.L
    lo, hi, half = half_width(instance)
    chunk = score_chunk(ProblemSize.of_instance(instance))
    given = [np.asarray(s, dtype=float) for s in starts]
    mean = np.broadcast_to(np.array([hi[0], 0.0, 0.0]), (n, L, 3)).copy()  # straight level flight at full speed
    if given and options.centre is CemCentre.STARTS:
        ranked = score_batch(instance, np.stack(given), weights, chunk)
        mean = given[lexicographic_best(ranked.layers, ranked.objective)].copy()
    used = given if options.with_starts else []
    # the population: the elites kept from the last iteration (at first the starts), then new draws
    controls = np.stack(used) if used else np.zeros((0, n, L, 3))
    keys = START_KEY + np.arange(len(used), dtype=np.int64)
    score = score_batch(instance, controls, weights, chunk) if used else None
    spread = np.broadcast_to(options.init_spread * half, (n, L, 3)).copy()
    floor = options.min_spread * half
    scored = len(used)
    for it in range(options.iterations):
        draws = np.clip(mean + spread * coloured_normals(rng, (options.samples, n, L, 3), options.colour), lo, hi)
        new = score_batch(instance, draws, weights, chunk)
        scored += options.samples
        draw_keys = it * options.samples + np.arange(options.samples, dtype=np.int64)
        if score is None:
            controls, keys, score = draws, draw_keys, new
        else:
            controls, keys, score = np.concatenate([controls, draws]), np.concatenate([keys, draw_keys]), score.join(new)
        order = np.argsort(keys, kind="stable")  # ties go to the earliest draw
        elite = order[lexicographic_ranking(score.layers[order], score.objective[order], options.elites)]
        controls, keys, score = controls[elite], keys[elite], score.take(elite)
        a = options.smoothing
        mean = a * controls.mean(axis=0) + (1 - a) * mean
        spread = np.maximum(a * controls.std(axis=0) + (1 - a) * spread, floor)
    if score is None:
        raise ValueError("the cross-entropy search needs at least one iteration")
    # the final choice among near-equal maxima: the earliest draw
    order = np.argsort(keys, kind="stable")
    first = order[lexicographic_best(score.layers[order], score.objective[order], j_tol=options.tie_tol)]
    rank = np.concatenate([[first], [k for k in range(len(keys)) if k != first]]).astype(np.int64)
    return CemResult(controls[rank], score.objective[rank], score.feasible[rank], score.layers[rank], keys[rank], scored)


def distinct_plans(controls: np.ndarray, count: int, distance: float, instance: PlanningInstance, taken: Sequence[np.ndarray] = ()) -> list[int]:
    """Indices of up to ``count`` plans of ``controls (C, N, L, 3)``, in their order, each
    distinct from the ``taken`` plans and from the ones picked before it: some command
    differs by more than ``distance`` times its box width."""
    lo, hi, half = half_width(instance)
    width = np.where(half > 0, 2 * half, 1.0)
    kept = [np.asarray(t, dtype=float) for t in taken]
    out: list[int] = []
    for k in range(controls.shape[0]):
        if len(out) >= count:
            break
        if all(np.max(np.abs(controls[k] - t) / width) > distance for t in kept):
            out.append(k)
            kept.append(controls[k])
    return out
