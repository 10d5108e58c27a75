"""The parameter vector of the NLP: what changes from slot to slot.

Everything an instance holds enters the NLP as a parameter value, never as a
constant baked into the expressions, so one NLP serves every slot of a shape. The
blocks, in order:

    x0       (N, 5)        planner's estimates of the UAV states at l = 0
    q        (M, L+1, 3)   predicted node positions at l = 0..L

then the blocks of every constraint spec of the shape, in registry order (each spec's
module lists them: :meth:`~covert_nmpc.model.specs.ConstraintSpec.nlp_blocks`), each
named ``<spec>.<block>`` (``snr.gain``, ``collision.coll_r2``, ...; a name declared twice
is refused when the layout is built, :class:`DuplicateBlock`), for the paper's constraints

    snr_shift(N, M)        D_h + E_j, added to d_hj in the robust SNR (18)
    gain     ()            link gain P P0 / sigma0^2 of f(d) = gain / d^a, (4)-(5)
    log_C    ()            log C, so that (18) reads log(sum_h f) - log C >= 0
    a        ()            path-loss exponent
    coll_r2  (P,)          (S_0 + D_h + D_g)^2 of the robust collision (19)
    coll_inv (P,)          1 / max(coll_r2, 1 m^2), the scale of (19)
    avg_thr  (N, M)        S_h + D_h + E_j of the robust average distance (20)
    avg_inv  (N, M)        1 / max(avg_thr, 1 m), the scale of (20)

and with first-step safety (planner i, the N-1 others h in index order, the K grid
commands in index order)

    fs_pos   (N-1, K, 3)   p_h^k, the others' positions after slot 1 for each command
    fs_r2    (N-1,)        (S_0 + D_h)^2 of the first-step collision constraint
    fs_inv   (N-1,)        1 / max(fs_r2, 1 m^2), its scale
    fs_worst (M,)          W_j, the others' smallest SNR contribution to node j at l = 1

then the blocks of every objective term of the shape, in registry order, named
``<term>.<block>`` (the disguise term's; the energy term's when it is on:
:mod:`covert_nmpc.model.specs.energy_term`)

    weight   (N, L)        w_h lambda^l of the objective (13)
    kappa    ()            angle weight of (10)
    sign     (N, M, L)     signs of dd for AbsMode.SIGN_FIX only

and the dynamics'

    tau, g   ()            slot length and gravity of the step (1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from covert_nmpc.model import PlanningInstance
from covert_nmpc.model.specs import DISGUISE
from covert_nmpc.model.specs.base import MIN_SCALE
from covert_nmpc.nmpc.options import ProblemShape

#: the distance scales never drop below this (m), so S_h = 0 stays finite
MIN_DISTANCE_SCALE = MIN_SCALE
#: The blocks every NLP has, read by everyone under these names; a spec's or term's own
#: blocks are named ``<spec>.<block>``.
SHARED_HEAD = ("x0", "q")
SHARED_TAIL = ("tau", "g")


def qualified(owner: str, block: str) -> str:
    """The NLP name of block ``block`` of the spec or term named ``owner``."""
    return f"{owner}.{block}"


#: The NLP name of the disguise term's sign block (AbsMode.SIGN_FIX), set round after round.
SIGN_BLOCK = qualified(DISGUISE.name, "sign")


class DuplicateBlock(ValueError):
    """Two blocks of one NLP have the same name (a spec or term declares a block twice,
    or two specs share a name): refused when the layout is built."""


def _owners(shape: ProblemShape) -> tuple:
    """The specs, then the objective terms, whose blocks the NLP of ``shape`` has."""
    return tuple(shape.specs()) + tuple(shape.terms())


def _blocks(shape: ProblemShape, with_signs: bool) -> tuple[tuple[str, tuple[int, ...]], ...]:
    N, M, L = shape.n_uavs, shape.n_nodes, shape.L
    blocks = [("x0", (N, 5)), ("q", (M, L + 1, 3))]
    for spec in shape.specs():
        blocks += [(qualified(spec.name, name), shp) for name, shp in spec.nlp_blocks(shape)]
    for term in shape.terms():
        blocks += [(qualified(term.name, name), shp) for name, shp in term.nlp_blocks(shape, with_signs)]
    blocks += [("tau", ()), ("g", ())]
    seen: set[str] = set()
    for name, _ in blocks:
        if name in seen:
            raise DuplicateBlock(f"NLP parameter block {name!r} is declared twice")
        seen.add(name)
    return tuple(blocks)


@dataclass(frozen=True)
class ParamLayout:
    """Names, shapes and offsets of the blocks of the flat parameter vector (C order)."""

    shape: ProblemShape
    with_signs: bool

    @property
    def blocks(self) -> tuple[tuple[str, tuple[int, ...]], ...]:
        return _blocks(self.shape, self.with_signs)

    @property
    def offsets(self) -> dict[str, tuple[int, tuple[int, ...]]]:
        out, at = {}, 0
        for name, shp in self.blocks:
            out[name] = (at, shp)
            at += math.prod(shp)
        return out

    @property
    def size(self) -> int:
        return sum(math.prod(shp) for _, shp in self.blocks)

    def symbols(self) -> "ParamSymbols":
        return ParamSymbols(self, ca.SX.sym("p", self.size))

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The flat vector from one array per block (missing blocks are an error)."""
        out = np.empty(self.size)
        for name, (at, shp) in self.offsets.items():
            arr = np.asarray(values[name], dtype=float)
            if arr.shape != shp:
                raise ValueError(f"parameter {name} must have shape {shp}, got {arr.shape}")
            out[at : at + arr.size] = arr.reshape(-1)
        return out


class ParamSymbols:
    """Symbolic access to the blocks by their NLP names: ``P.get('q', j, l)`` is the SX
    of q[j, l, :], ``P.get('snr.gain')`` the SNR spec's gain."""

    def __init__(self, layout: ParamLayout, vector: ca.SX) -> None:
        self.layout = layout
        self.vector = vector
        self._offsets = layout.offsets

    def get(self, name: str, *index: int) -> ca.SX:
        at, shp = self._offsets[name]
        strides = [math.prod(shp[k + 1 :]) for k in range(len(shp))]
        start = at + sum(i * s for i, s in zip(index, strides))
        length = math.prod(shp[len(index) :])
        return self.vector[start : start + length]

    def of(self, owner: str) -> "OwnParams":
        """The view of spec or term ``owner``: its own blocks by their short names."""
        return OwnParams(self, owner)


class OwnParams:
    """What a spec or term reads of the parameters: ``get('gain')`` its own block
    ``<owner>.gain``; a name with a dot (another spec's block, ``snr.gain``) or a shared
    block (``x0``, ``q``, ``tau``, ``g``) as it is."""

    def __init__(self, symbols: ParamSymbols, owner: str) -> None:
        self.symbols = symbols
        self.owner = owner
        self.layout = symbols.layout
        self.vector = symbols.vector

    def get(self, name: str, *index: int) -> ca.SX:
        shared = "." in name or name in SHARED_HEAD + SHARED_TAIL
        return self.symbols.get(name if shared else qualified(self.owner, name), *index)


def instance_values(instance: PlanningInstance, with_signs: bool) -> dict[str, np.ndarray]:
    """Parameter blocks of an instance by their NLP names (sign block ``disguise.sign``:
    all +1, set later by the caller; each constraint spec's and term's blocks from its
    ``nlp_values``, named ``<spec>.<block>``)."""
    p = instance.params
    shape = ProblemShape.of(instance)
    values = {"x0": instance.uav_states, "q": instance.node_trajectories}
    for spec in shape.specs():
        values.update({qualified(spec.name, k): v for k, v in spec.nlp_values(instance, shape).items()})
    for term in shape.terms():
        values.update({qualified(term.name, k): v for k, v in term.nlp_values(instance, with_signs).items()})
    values.update({"tau": np.array(p.tau), "g": np.array(p.g)})
    return values
