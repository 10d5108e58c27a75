"""The discrete control set (14) and its index order (docs/model.md section 6).

    v   = s_v   V_max   / n_v,    s_v   = 1..n_v
    mu  = s_mu  U_max   / n_mu,   s_mu  = -n_mu..n_mu
    phi = s_phi Phi_max / n_phi,  s_phi = -n_phi..n_phi

Commands are indexed lexicographically over (s_v, s_mu, s_phi), s_phi fastest. A
sequence (k_1..k_L) has k_1 most significant, so its integer code is
sum_l k_l K^(L-l); a combination orders UAV 0's sequence first.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from covert_nmpc.model.kinematics import SlotRates, slot_rates
from covert_nmpc.model.params import ModelParams


@lru_cache(maxsize=64)
def _commands(params: ModelParams) -> np.ndarray:
    """The grid's commands, made once per parameter set (planners ask every slot)."""
    p = params
    s_v = np.arange(1, p.n_v + 1)
    s_mu = np.arange(-p.n_mu, p.n_mu + 1)
    s_phi = np.arange(-p.n_phi, p.n_phi + 1)
    grid = np.stack(np.meshgrid(s_v, s_mu, s_phi, indexing="ij"), axis=-1).reshape(-1, 3)
    scale = np.array([p.V_max / p.n_v, p.U_max / p.n_mu, p.Phi_max / p.n_phi])
    out = grid * scale
    out.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def _rates(params: ModelParams) -> SlotRates:
    return slot_rates(_commands(params), params.tau, params.g)


@dataclass(frozen=True)
class ControlGrid:
    """The K commands of (14) and the K^L sequences over a horizon."""

    params: ModelParams

    @property
    def commands(self) -> np.ndarray:
        """``(K, 3)`` array of [v, mu, phi], in index order (read-only)."""
        return _commands(self.params)

    @property
    def rates(self) -> SlotRates:
        """:func:`~covert_nmpc.model.kinematics.slot_rates` of the commands, for
        :func:`~covert_nmpc.model.kinematics.advance` (read-only arrays; do not modify)."""
        return _rates(self.params)

    @property
    def size(self) -> int:
        """K = n_v (2 n_mu + 1)(2 n_phi + 1)."""
        p = self.params
        return p.n_v * (2 * p.n_mu + 1) * (2 * p.n_phi + 1)

    def index(self, s_v: int, s_mu: int, s_phi: int) -> int:
        """Index of the command with grid coordinates (s_v, s_mu, s_phi)."""
        p = self.params
        if not (1 <= s_v <= p.n_v and abs(s_mu) <= p.n_mu and abs(s_phi) <= p.n_phi):
            raise ValueError(f"grid coordinates out of range: {(s_v, s_mu, s_phi)}")
        return ((s_v - 1) * (2 * p.n_mu + 1) + (s_mu + p.n_mu)) * (2 * p.n_phi + 1) + (s_phi + p.n_phi)

    def sequences(self, n_slots: int | None = None) -> np.ndarray:
        """All K^L sequences as an ``(K^L, L)`` index array, in order (row r has code r)."""
        n = self.params.L if n_slots is None else n_slots
        codes = np.arange(self.size**n)
        return self.decode(codes, n)

    def decode(self, codes: np.ndarray, n_slots: int | None = None) -> np.ndarray:
        """Sequence codes to ``(..., L)`` command indices (k_1 most significant)."""
        n = self.params.L if n_slots is None else n_slots
        codes = np.asarray(codes, dtype=np.int64)
        powers = self.size ** np.arange(n - 1, -1, -1, dtype=np.int64)
        return (codes[..., None] // powers) % self.size

    def encode(self, sequences: np.ndarray) -> np.ndarray:
        """``(..., L)`` command indices to integer sequence codes."""
        seq = np.asarray(sequences, dtype=np.int64)
        powers = self.size ** np.arange(seq.shape[-1] - 1, -1, -1, dtype=np.int64)
        return np.sum(seq * powers, axis=-1)

    def controls(self, sequences: np.ndarray) -> np.ndarray:
        """Command indices ``(..., L)`` to controls ``(..., L, 3)``."""
        return self.commands[np.asarray(sequences, dtype=np.int64)]

    def project(self, controls: np.ndarray) -> np.ndarray:
        """Nearest grid command per slot for continuous ``controls (..., L, 3)``.

        Distances are measured after scaling each axis by its grid step (or its
        bound when the axis has one level), so no axis dominates. Returns indices.
        """
        p = self.params
        scale = np.array([p.V_max / p.n_v, max(p.U_max / p.n_mu, 1e-12), max(p.Phi_max / p.n_phi, 1e-12)])
        diff = (np.asarray(controls)[..., None, :] - self.commands) / scale
        return np.argmin(np.sum(diff * diff, axis=-1), axis=-1)

    @property
    def lower(self) -> np.ndarray:
        """Lower corner of the hull of the grid: [V_max/n_v, -U_max, -Phi_max]."""
        p = self.params
        return np.array([p.V_max / p.n_v, -p.U_max, -p.Phi_max])

    @property
    def upper(self) -> np.ndarray:
        """Upper corner of the hull of the grid: [V_max, U_max, Phi_max]."""
        p = self.params
        return np.array([p.V_max, p.U_max, p.Phi_max])
