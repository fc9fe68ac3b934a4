"""tmjax.sensitivity: forward-mode derivatives through the solve vs finite differences (tier: analytic)."""

import numpy as np
import pytest

import tmjax
from tmjax.sensitivity import sensitivity

SET = tmjax.SolverSettings(rtol=1e-10, atol=1e-10)


def _fd(case, field, h, output):
    hi = tmjax.simulate([{**case, field: case[field] + h}], settings=SET)[output].iloc[0]
    lo = tmjax.simulate([{**case, field: case[field] - h}], settings=SET)[output].iloc[0]
    return (hi - lo) / (2 * h)


def test_3dof_derivatives_and_azimuth():
    case = dict(missile="pipe12", dof=3, flight_parameter=0.004, ytc0=120.0, xtc0=30.0, vmax=100.0, utc=13.0)
    df = sensitivity([case], outputs=("range", "impact_time"), wrt=("vmax", "utc", "azimuth"))
    assert df["status"].iloc[0] == "ok"
    assert df["d_range_d_vmax"].iloc[0] == pytest.approx(_fd(case, "vmax", 1e-3, "range"), rel=1e-5)
    assert df["d_impact_time_d_utc"].iloc[0] == pytest.approx(_fd(case, "utc", 1e-3, "impact_time"), rel=1e-5)
    # elasticity = d ln y / d ln x
    e = df["e_range_vmax"].iloc[0]
    assert e == pytest.approx(df["d_range_d_vmax"].iloc[0] * 100.0 / df["range"].iloc[0])
    # azimuth: rotate the centre about the release point by +-h degrees
    d, az0 = np.hypot(30.0, 120.0), np.degrees(np.arctan2(-30.0, 120.0))
    def at(az):
        a = np.radians(az)
        return tmjax.simulate([{**case, "xtc0": -d * np.sin(a), "ytc0": d * np.cos(a)}], settings=SET)["range"].iloc[0]
    fd = (at(az0 + 1e-3) - at(az0 - 1e-3)) / 2e-3
    assert df["d_range_d_azimuth"].iloc[0] == pytest.approx(fd, rel=1e-4)


def test_bad_parameter_name():
    with pytest.raises(ValueError, match="wrt"):
        sensitivity([dict(missile="pipe12")], wrt=("warp",))
