"""ModelParams validation: every impossible value is an InputError naming field and value."""

from __future__ import annotations

import math

import pytest

from covert_nmpc.errors import InputError
from covert_nmpc.model import ModelParams

BAD = [
    ({"Z_min": 240.0}, "params.Z_min", "240"),
    ({"Z_min": 300.0}, "params.Z_min", "300"),
    ({"Z_min": 100.0, "Z_max": 90.0}, "params.Z_min", "90"),
    ({"Z_min": -5.0}, "params.Z_min", "-5"),
    ({"n_v": 0}, "params.n_v", "0"),
    ({"n_mu": -1}, "params.n_mu", "-1"),
    ({"n_phi": 0}, "params.n_phi", "0"),
    ({"L": 0}, "params.L", "0"),
    ({"L": 2.5}, "params.L", "2.5"),
    ({"L": True}, "params.L", "True"),
    ({"S0": -1.0}, "params.S0", "-1"),
    ({"V_max": -30.0}, "params.V_max", "-30"),
    ({"V_max": 0.0}, "params.V_max", "0"),
    ({"U_max": -1.0}, "params.U_max", "-1"),
    ({"Phi_max": -0.1}, "params.Phi_max", "-0.1"),
    ({"Phi_max": 1.6}, "params.Phi_max", "1.6"),
    ({"tau": 0.0}, "params.tau", "0"),
    ({"a": 0.0}, "params.a", "0"),
    ({"kappa": -100.0}, "params.kappa", "-100"),
    ({"g": 0.0}, "params.g", "0"),
    ({"fading": 0.0}, "params.fading", "0"),
    ({"fading": 1.5}, "params.fading", "1.5"),
    ({"theta_max": 0.0}, "params.theta_max", "0"),
    ({"theta_max": 2.0}, "params.theta_max", "2"),
    ({"V_max": "30"}, "params.V_max", "'30'"),
    ({"C_db": None}, "params.C_db", "None"),
    ({"P_dbm": [20]}, "params.P_dbm", "[20]"),
    ({"kappa": math.nan}, "params.kappa", "nan"),
    ({"P0_db": -math.inf}, "params.P0_db", "-inf"),
    ({"theta_max": "0.5"}, "params.theta_max", "'0.5'"),
]


@pytest.mark.parametrize("changes,field,shown", BAD, ids=[f"{c[1]}={list(c[0].values())[0]!r}" for c in BAD])
def test_invalid_values_name_field_and_value(changes: dict, field: str, shown: str) -> None:
    with pytest.raises(InputError) as err:
        ModelParams(**changes)
    assert err.value.field == field, f"{changes}: error names {err.value.field!r} ({err.value})"
    assert shown in err.value.message, f"{changes}: message {err.value.message!r} does not show {shown!r}"


def test_from_dict_prefixes_the_field() -> None:
    with pytest.raises(InputError) as err:
        ModelParams.from_dict({"Z_min": 250.0}, prefix="model")
    assert err.value.field == "model.Z_min"
    with pytest.raises(InputError) as err:
        ModelParams.from_dict({"zmin": 60}, prefix="model")
    assert err.value.field == "model.zmin" and "unknown key" in err.value.message
    with pytest.raises(InputError) as err:
        ModelParams.from_dict([("Z_min", 60)])
    assert err.value.field == "params"


def test_valid_values_and_normalisation() -> None:
    p = ModelParams(L=4.0, n_v=2.0, S0=0.0, U_max=0.0, P0_db=-50.0, C_db=-3.0, theta_max=math.pi / 2, fading=1.0)
    assert p.L == 4 and isinstance(p.L, int) and isinstance(p.n_v, int)
    assert p.horizon_weights == (1.0, 1.0, 1.0, 1.0)
    assert ModelParams(fading=0.5, L=3).horizon_weights == pytest.approx((0.5, 0.25, 0.125))


def test_dict_round_trip() -> None:
    p = ModelParams(theta_max=0.4, n_phi=2, fading=0.8)
    assert ModelParams.from_dict(p.to_dict()) == p
    assert set(p.to_dict()) >= {"P_dbm", "noise_dbm", "P0_db", "a", "C_db", "kappa", "S0", "V_max", "U_max",
                                "Phi_max", "Z_min", "Z_max", "tau", "L", "n_v", "n_mu", "n_phi", "theta_max", "fading"}


def test_frozen() -> None:
    p = ModelParams()
    with pytest.raises(AttributeError):
        p.L = 5  # type: ignore[misc]
