"""The report's equivalent 3-DOF flight parameter (Section IV-C-1).

"In the second [method], the drag coefficient values of a 6-DOF trajectory were averaged
over the time of flight" (line ~1531): the time-averaged drag coefficient along a 6-DOF
trajectory, times the reference area over the mass, is a constant flight parameter
C_D A/m for a 3-DOF rerun in the same wind. The report's car: average C_D 2.5-2.8 on the
frontal area (drop tests 2.8); a 3-DOF rerun within ~22 % in speed and 13-18 % in range.
"""

from __future__ import annotations

import numpy as np

from .api import simulate, trajectory
from .missiles import make_body

__all__ = ["average_drag_coefficient", "equivalent_flight_parameter", "three_dof_rerun"]


def average_drag_coefficient(case, n: int = 2001, settings=None) -> float:
    """Time average of the instantaneous C_D (model wind axes) over the 6-DOF flight [-]."""
    hist = trajectory(case, n=n, settings=settings).dropna(subset=["CD"])
    t, cd = hist["t"].to_numpy(), hist["CD"].to_numpy()
    return float(np.trapezoid(cd, t) / (t[-1] - t[0]))


def equivalent_flight_parameter(case, n: int = 2001, settings=None) -> dict:
    """Average C_D and the flight parameter C_D A_ref / m [m^2/kg] of a 6-DOF case."""
    cd = average_drag_coefficient(case, n=n, settings=settings)
    missile = case.get("missile", "pipe12")
    mass = case.get("mass")
    body = make_body(missile, mass=mass, cg_offset=float(case.get("cg_offset", 0.0)))
    m = float(body.mass_properties.mass) if mass is None else float(mass)
    return {"average_cd": cd, "reference_area": float(body.area), "mass": m,
            "flight_parameter": cd * float(body.area) / m}


def three_dof_rerun(case, n: int = 2001, settings=None):
    """6-DOF result, the equivalent flight parameter and the 3-DOF rerun, as one DataFrame."""
    eq = equivalent_flight_parameter(case, n=n, settings=settings)
    six = dict(case)
    three = {k: v for k, v in case.items() if k not in ("yaw", "pitch", "roll", "p0", "q0", "r0",
                                                         "formulation", "cg_offset", "regime")}
    three.update(dof=3, flight_parameter=eq["flight_parameter"])
    df = simulate([six, three], settings=settings)
    df["average_cd"] = [eq["average_cd"], np.nan]
    return df
