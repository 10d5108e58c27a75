"""Channel, SNR and combined SNR (3)-(6) against hand-computed dB values.

Link budget of the default scenarios (docs/model.md section 1): P = 20 dBm = 0.1 W,
sigma0^2 = -80 dBm = 1e-11 W, P0 = -20 dB, so P P0 / sigma0^2 = 1e8 = 80 dB and
SNR(d) = 80 dB - 30 log10(d). The paper's literal P0 = -50 dB gives 50 dB.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from covert_nmpc.model import ModelParams, combined_snr, distances, range_for_threshold, snr
from covert_nmpc.model.params import db_to_linear, dbm_to_watt, linear_to_db

DEFAULT = ModelParams()
LITERAL = ModelParams(P0_db=-50.0)


def db(x: float) -> float:
    return 10.0 * math.log10(x)


def test_unit_conversions() -> None:
    assert DEFAULT.P_watt == pytest.approx(0.1, rel=1e-12)
    assert DEFAULT.noise_watt == pytest.approx(1e-11, rel=1e-12)
    assert DEFAULT.P0 == pytest.approx(1e-2, rel=1e-12)
    assert DEFAULT.C == pytest.approx(10**0.5, rel=1e-12)
    assert dbm_to_watt(30.0) == pytest.approx(1.0)
    assert db_to_linear(-30.0) == pytest.approx(1e-3)
    assert linear_to_db(1000.0) == pytest.approx(30.0)
    assert linear_to_db(0.0) == -math.inf


def test_link_gain_80_db_and_50_db() -> None:
    assert db(DEFAULT.link_gain) == pytest.approx(80.0, abs=1e-9), f"link gain {db(DEFAULT.link_gain)} dB"
    assert db(LITERAL.link_gain) == pytest.approx(50.0, abs=1e-9), f"link gain {db(LITERAL.link_gain)} dB"


@pytest.mark.parametrize(
    "d,expected_db",
    [(1.0, 80.0), (10.0, 50.0), (100.0, 20.0), (316.227766, 5.0), (1000.0, -10.0), (200.0, 80.0 - 30 * math.log10(200.0))],
)
def test_snr_hand_values(d: float, expected_db: float) -> None:
    got = db(float(snr(d, DEFAULT)))
    assert got == pytest.approx(expected_db, abs=1e-5), f"SNR at {d} m: {got:.6f} dB, expected {expected_db:.6f} dB"


def test_snr_literal_budget() -> None:
    # 50 dB - 30 log10(31.62 m) = 5 dB: the paper's budget meets C only below Z_min
    assert db(float(snr(31.6227766, LITERAL))) == pytest.approx(5.0, abs=1e-6)
    assert db(float(snr(60.0, LITERAL))) == pytest.approx(50.0 - 30 * math.log10(60.0), abs=1e-9)


def test_snr_with_other_exponent() -> None:
    p = ModelParams(a=2.0)
    assert db(float(snr(100.0, p))) == pytest.approx(80.0 - 40.0, abs=1e-9)


def test_combined_snr_sums_linear_values() -> None:
    # UAVs at 100 m and 200 m from node 0; 316.23 m and 316.23 m from node 1
    d = np.array([[100.0, 316.227766], [200.0, 316.227766]])  # (N=2, M=2)
    F = combined_snr(d, DEFAULT)
    assert F.shape == (2,)
    assert F[0] == pytest.approx(100.0 + 12.5, rel=1e-12), f"F_0 = {F[0]} (expected 100 + 12.5)"
    assert db(F[1]) == pytest.approx(5.0 + db(2.0), abs=1e-6), f"F_1 = {db(F[1])} dB (expected 5 + 3.01 dB)"
    # batch and another uav axis
    batch = np.stack([d, 2 * d])
    np.testing.assert_allclose(combined_snr(batch, DEFAULT), np.stack([F, F / 8]), rtol=1e-12)
    np.testing.assert_allclose(combined_snr(d.T, DEFAULT, uav_axis=-1), F, rtol=1e-12)


@pytest.mark.parametrize(
    "params,n,expected",
    # 10^(75/30) n^(1/3) m and 10^(45/30) n^(1/3) m (80 dB or 50 dB budget, C = 5 dB, a = 3)
    [(DEFAULT, 1, 316.2278), (DEFAULT, 2, 398.4220), (DEFAULT, 3, 456.0794), (LITERAL, 1, 31.62278), (LITERAL, 2, 39.84220)],
)
def test_range_for_threshold(params: ModelParams, n: int, expected: float) -> None:
    got = range_for_threshold(n, params)
    assert got == pytest.approx(expected, rel=1e-6), f"{n} UAV(s), P0 = {params.P0_db} dB: {got:.4f} m, expected {expected} m"
    # at that common range the n UAVs together sit exactly on C
    assert db(n * float(snr(got, params))) == pytest.approx(params.C_db, abs=1e-9)


def test_distances_against_cdist() -> None:
    rng = np.random.default_rng(0)
    uavs = rng.uniform(-300, 300, (3, 3))
    nodes = np.c_[rng.uniform(-300, 300, (4, 2)), np.zeros(4)]
    np.testing.assert_allclose(distances(uavs, nodes), cdist(uavs, nodes), rtol=1e-13)
    batch_u = rng.uniform(-300, 300, (5, 3, 3))
    got = distances(batch_u, nodes)
    assert got.shape == (5, 3, 4)
    for b in range(5):
        np.testing.assert_allclose(got[b], cdist(batch_u[b], nodes), rtol=1e-13)


def test_distance_hand_value() -> None:
    d = distances(np.array([[30.0, 40.0, 120.0]]), np.array([[0.0, 0.0, 0.0]]))
    assert d[0, 0] == pytest.approx(130.0, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    d=st.floats(1.0, 5e3),
    P0=st.floats(-60.0, 0.0),
    a=st.floats(1.5, 4.0),
)
def test_snr_in_db_is_affine_in_log_distance(d: float, P0: float, a: float) -> None:
    p = ModelParams(P0_db=P0, a=a)
    expected = p.P_dbm - p.noise_dbm + P0 - 10 * a * math.log10(d)
    got = db(float(snr(d, p)))
    assert got == pytest.approx(expected, abs=1e-9), f"d={d}, P0={P0}, a={a}: {got} dB vs {expected} dB"


@settings(max_examples=30, deadline=None)
@given(ds=st.lists(st.floats(10.0, 2e3), min_size=1, max_size=5))
def test_combined_snr_is_sum_of_singles(ds: list[float]) -> None:
    F = float(combined_snr(np.array(ds)[:, None], DEFAULT)[0])
    singles = math.fsum(DEFAULT.link_gain / x**3 for x in ds)
    assert F == pytest.approx(singles, rel=1e-12)
