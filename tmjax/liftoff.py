"""Lift-off of objects at rest on the ground, and the smallest tornado that lifts them.

The report left open "whether objects can become airborne" (Summary, L10: the next phase
"will focus on the near-ground wind field and injection mechanisms"); its car runs start
on the ground and never lift off (Section IV-B-6, L1624: "the car was initially on the
ground and never lifted off in any of the cases studied ... The result that the car never
lifted from the ground in any of the runs is, itself, of considerable significance").

:func:`liftoff` runs a case in two phases:

1. **On the ground.** The body lies at rest on the ground (attitude from ``yaw``,
   ``pitch``, ``roll``; ``z0`` and the initial velocities and rates are not used: at rest
   means zero velocity) and moves under its aerodynamic loads, its weight and the ground
   reaction of :mod:`tmjax.contact` (normal force, Coulomb friction ``friction``, no
   penetration): it may stay, slide, roll, tip or lift. The aerodynamics are the
   on-ground coefficients of :mod:`tmjax.ground_effect` (``ground_effect`` defaults to
   "on" here). The phase ends when the contact force has vanished and the body is clear
   of the ground (its lowest point ``tmjax.contact.LIFT_CLEARANCE`` = 2 cm up: smaller
   hops, such as a rolling rim's, stay on the ground), or at ``t_max``.
2. **In flight.** From the state at lift-off the ordinary flight of :func:`tmjax.simulate`
   (same case columns, same outputs, ending at the impact of the reference point, z = 0).
   The flight restarts as a case of its own: the storm centre is moved to where it is at
   lift-off relative to the lift-off point (x_tc0 + u_tc t_l - x_l, ...) and t_max is
   shortened by t_l, which is exact for every wind field that is steady in a frame
   translating with the storm (report, Rankine, uniform and RG 1.76 fields; a registered
   user field with its own time dependence is refused).

:func:`liftoff_threshold` finds by bisection on V_max the smallest tornado that lifts an
object at rest at a given place relative to the storm's track (every bisection round runs
``points`` values of V_max as one vectorised batch).
"""

from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ._compile_cache import compiled_program
from .api import (
    NUMERIC_FIELDS,
    OUTPUT_COLUMNS,
    _padded_chunks,
    build_model,
    case_groups,
    case_queue_program,
    simulate,
)
from .cases import FIELD_BY_NAME, CaseError, normalise_cases
from .contact import LIFT_CLEARANCE, contact_loads, make_contact, resting_height
from .dynamics import SixDof
from .fields import BUILTIN_FIELDS
from .missiles import missile_entry
from .rigid_body import euler_from_quaternion, rotation_matrix
from .solver.settings import STATUS_NAMES, SolverSettings, Status

__all__ = ["liftoff", "liftoff_threshold", "check_cases", "LIFTOFF_COLUMNS", "REST_SETTINGS"]

#: Solver settings of the on-ground phase: the contact is stiff (1 mm static sink, 0.01 m/s
#: slip speed, tmjax.contact), so steps of ~1 ms; a relative tolerance of 1e-6 on a state
#: that sits still is ample for the lift-off time (tests/test_liftoff.py).
REST_SETTINGS = SolverSettings(rtol=1e-6, atol=1e-6, kink_steps=False, max_steps=65536)

#: Outputs of the on-ground phase (SI): lifted (bool), lift-off time and the reference
#: point's state at lift-off, the largest speed on the ground, then simulate's outputs.
LIFTOFF_COLUMNS = {
    "lifted": "-",
    "liftoff_time": "s",
    "liftoff_x": "m",
    "liftoff_y": "m",
    "liftoff_z": "m",
    "liftoff_u": "m/s",
    "liftoff_v": "m/s",
    "liftoff_w": "m/s",
    "liftoff_yaw": "deg",
    "liftoff_pitch": "deg",
    "liftoff_roll": "deg",
    "liftoff_p": "rad/s",
    "liftoff_q": "rad/s",
    "liftoff_r": "rad/s",
    "ground_max_speed": "m/s",
    "ground_x": "m",
    "ground_y": "m",
    "ground_speed": "m/s",
    "ground_status": "-",
}
_STATE = (
    "liftoff_x",
    "liftoff_y",
    "liftoff_z",
    "liftoff_u",
    "liftoff_v",
    "liftoff_w",
    "liftoff_yaw",
    "liftoff_pitch",
    "liftoff_roll",
    "liftoff_p",
    "liftoff_q",
    "liftoff_r",
)


def _rest_model(params: dict, group: dict):
    """The on-ground model (SixDof with contact) and its state at rest."""
    p = dict(params)
    zero = 0.0 * params["z0"]
    for k in ("u0", "v0", "w0", "p0", "q0", "r0"):
        p[k] = zero
    model, y = build_model(p, group)
    mass = model.body.mass_properties.mass
    contact = make_contact(group["missile"], mass, params["gravity"], params["friction"])
    model = SixDof(
        tornado=model.tornado,
        body=model.body,
        environment=model.environment,
        formulation=model.formulation,
        ground=model.ground,
        contact=contact,
    )
    T = rotation_matrix(y.quaternion)
    p["z0"] = resting_height(contact, T, mass, params["gravity"])
    _, y0 = build_model(p, group)
    return model, y0


def _depth(model, y):
    """Depth of the deepest contact point plus LIFT_CLEARANCE: the on-ground phase's
    'height', whose crossing of zero is the lift-off (the contact force has vanished and
    the lowest point is LIFT_CLEARANCE above the ground; tmjax.contact)."""
    ref = model.reference_point(y)
    T = rotation_matrix(y.quaternion)
    loads = contact_loads(model.contact, T, ref.position, ref.velocity, model.angular_velocity(y))
    return loads.depth + LIFT_CLEARANCE


def _rest_outputs(model, sol) -> dict:
    ref = model.reference_point(sol.y_final)
    euler = euler_from_quaternion(sol.y_final.quaternion)
    omega = model.angular_velocity(sol.y_final)
    values = [*ref.position, *ref.velocity, *euler, *omega]
    out = dict(zip(_STATE, values, strict=True))
    out["liftoff_time"] = sol.t_final
    out["ground_max_speed"] = sol.maxima[0]
    out["status"] = sol.status
    out["steps"] = sol.accepted
    return out


def _rest_program(group: dict, settings: SolverSettings):
    """The on-ground phase as :func:`tmjax.simulate`'s queue program: the model at rest
    (:func:`_rest_model`), the contact depth as the event whose zero is the lift-off
    (:func:`_depth`), the state at lift-off as the outputs."""
    return case_queue_program(
        group,
        settings,
        build=_rest_model,
        event=lambda model, p: lambda y: _depth(model, y),
        outputs=lambda model, sol, p: _rest_outputs(model, sol),
    )


@lru_cache(maxsize=32)
def _compiled_rest(group_items: tuple, settings: SolverSettings, queue: int):
    specs = (
        {k: jax.ShapeDtypeStruct((queue,), jnp.float64) for k in NUMERIC_FIELDS},
        jax.ShapeDtypeStruct((), jnp.int32),
    )
    return compiled_program(
        "liftoff-rest",
        (group_items, settings, queue),
        _rest_program(dict(group_items), settings),
        *specs,
    )


def _check(frame: pd.DataFrame) -> None:
    for i, row in frame.iterrows():
        if int(row["dof"]) != 6:
            raise CaseError(
                f"column 'dof', row {i}: liftoff needs dof = 6 (a body lying on the ground)"
            )
        if row["wind_field"] not in BUILTIN_FIELDS and not str(row["wind_field"]).startswith(
            "rg1.76"
        ):
            raise CaseError(
                f"column 'wind_field', row {i}: {row['wind_field']!r}: liftoff restarts the "
                "flight at lift-off in the storm's frame, exact only for the built-in fields "
                f"{list(BUILTIN_FIELDS)} and the rg1.76 presets"
            )
        shape = missile_entry(row["missile"])["shape"]
        if shape == "sphere":
            raise CaseError(
                f"column 'missile', row {i}: {row['missile']!r} is a sphere; liftoff needs a "
                "cylinder, plank, box or car"
            )


def _as_records(cases) -> list[dict]:
    if isinstance(cases, dict):
        cases = [cases]
    if isinstance(cases, pd.DataFrame):
        cases = cases.to_dict("records")
    return [{"ground_effect": "on", **c} for c in cases]


def check_cases(cases) -> pd.DataFrame:
    """Validate ``cases`` for :func:`liftoff` without computing anything: the normalised
    frame (ground_effect defaulting to "on"), or CaseError naming the column and row."""
    frame = normalise_cases(_as_records(cases))
    _check(frame)
    return frame


def liftoff(
    cases,
    *,
    settings: SolverSettings | None = None,
    rest_settings: SolverSettings | None = None,
    queue: int = 256,
    flight: bool = True,
) -> pd.DataFrame:
    """Objects at rest on the ground: whether, when and how they lift off, then their flight.

    Parameters
    ----------
    cases : DataFrame, dict or list of dicts (the columns of :func:`tmjax.simulate`); here
        ``ground_effect`` defaults to "on" and ``friction`` is the Coulomb coefficient of
        the ground; ``z0``, ``u0`` .. ``w0`` and ``p0`` .. ``r0`` are not used (at rest).
    settings : solver settings of the flight after lift-off (default :class:`SolverSettings`)
    rest_settings : solver settings of the on-ground phase (default :data:`REST_SETTINGS`)
    queue : cases per compiled call of the on-ground program
    flight : run the flight after lift-off (False: the on-ground phase only, as
        :func:`liftoff_threshold` needs)

    Returns
    -------
    DataFrame: the inputs, :data:`LIFTOFF_COLUMNS` (``ground_x``, ``ground_y``,
    ``ground_speed``: where the on-ground phase ended, at lift-off or t_max; the
    ``liftoff_*`` state only where it lifted) and the flight outputs of
    :data:`tmjax.OUTPUT_COLUMNS` (NaN where the object did not lift off). ``impact_time``
    counts from t = 0; ``x_impact``, ``y_impact`` and ``range`` are from the rest position;
    ``max_range`` and ``max_height`` are those of the flight, the former from the lift-off
    point. ``ground_status``: "liftoff", "no_liftoff" (t_max reached on the ground) or a
    solver failure.
    """
    rest_settings = rest_settings or REST_SETTINGS
    frame = check_cases(cases)
    n = len(frame)
    out = {k: np.full(n, np.nan) for k in (*_STATE, "liftoff_time", "ground_max_speed")}
    status = np.full(n, Status.INVALID)
    for group, rows in case_groups(frame):
        program = _compiled_rest(tuple(sorted(group.items())), rest_settings, queue)
        for target, batch, k in _padded_chunks(frame, rows, queue, lambda m: queue):
            res, _ = jax.device_get(program(batch, np.int32(k)))
            for name in out:
                out[name][target] = np.asarray(res[name])[:k]
            status[target] = np.asarray(res["status"])[:k]
    df = frame.copy()
    lifted = status == Status.OK
    for name, values in out.items():
        df[name] = np.where(lifted | (name == "ground_max_speed"), values, np.nan)
    # where the ground phase ended (lift-off or t_max): position and speed of O
    df["ground_x"], df["ground_y"] = out["liftoff_x"], out["liftoff_y"]
    df["ground_speed"] = np.sqrt(
        out["liftoff_u"] ** 2 + out["liftoff_v"] ** 2 + out["liftoff_w"] ** 2
    )
    df["lifted"] = lifted
    df["liftoff_time"] = np.where(lifted, out["liftoff_time"], np.nan)
    df["ground_status"] = [
        "liftoff" if s == Status.OK else "no_liftoff" if s == Status.T_MAX else STATUS_NAMES[int(s)]
        for s in status
    ]
    flight_cols = list(OUTPUT_COLUMNS)
    for c in flight_cols:
        df[c] = np.nan if c != "status" else "not_flown"
    if flight and lifted.any():
        sub = frame[lifted].copy()
        t_l = out["liftoff_time"][lifted]
        x_l, y_l = out["liftoff_x"][lifted], out["liftoff_y"][lifted]
        sub["xtc0"] = sub["xtc0"].to_numpy() + sub["utc"].to_numpy() * t_l - x_l
        sub["ytc0"] = sub["ytc0"].to_numpy() + sub["vtc"].to_numpy() * t_l - y_l
        sub["t_max"] = np.maximum(sub["t_max"].to_numpy() - t_l, 1e-3)
        for src, dst in zip(
            _STATE[2:],
            ("z0", "u0", "v0", "w0", "yaw", "pitch", "roll", "p0", "q0", "r0"),
            strict=True,
        ):
            sub[dst] = out[src][lifted]
        sub["z0"] = np.maximum(sub["z0"].to_numpy(), 1e-6)
        flown = simulate(sub.reset_index(drop=True), settings=settings)
        idx = np.nonzero(lifted)[0]
        for c in flight_cols:
            df.loc[df.index[idx], c] = flown[c].to_numpy()
        ok = flown["status"].to_numpy() == "ok"
        df.loc[df.index[idx], "impact_time"] = flown["impact_time"].to_numpy() + t_l
        xi = flown["x_impact"].to_numpy() + x_l
        yi = flown["y_impact"].to_numpy() + y_l
        df.loc[df.index[idx], "x_impact"] = np.where(ok, xi, np.nan)
        df.loc[df.index[idx], "y_impact"] = np.where(ok, yi, np.nan)
        df.loc[df.index[idx], "range"] = np.where(ok, np.hypot(xi, yi), np.nan)
    df.attrs["units"] = {
        **{f.name: f.unit for f in FIELD_BY_NAME.values()},
        **LIFTOFF_COLUMNS,
        **OUTPUT_COLUMNS,
    }
    return df


def liftoff_threshold(
    case: dict,
    *,
    column: str = "vmax",
    bracket=(20.0, 150.0),
    rounds: int = 4,
    points: int = 8,
    rest_settings: SolverSettings | None = None,
) -> dict:
    """Smallest V_max [m/s] that lifts an object at rest (bisection on the vectorised engine).

    ``case``: one case of :func:`liftoff` (the missile, its attitude and friction, the storm's
    other parameters and its centre relative to the object, ``xtc0``, ``ytc0``). ``column``:
    the case column searched (default ``vmax``; any numeric column, e.g. ``utc`` for the
    uniform wind field), within ``bracket`` (SI). Each round runs ``points`` values spread
    over the current bracket as one batch and keeps the sub-interval where lift-off first
    occurs (lift-off is assumed monotone in the column: a stronger storm of the same shape
    lifts whatever a weaker one lifts); after ``rounds`` rounds the bracket is
    (hi - lo) / (points + 1)^rounds wide. The on-ground phase only is run (no flight).

    Returns dict(threshold, lo, hi, evaluations): ``threshold`` is the bracket's upper end
    (NaN if bracket[1] does not lift the object; bracket[0] if that already does).
    """
    field = FIELD_BY_NAME.get(column)
    if field is None or field.kind == "string":
        raise ValueError(f"column: {column!r} is not a numeric case column")
    lo, hi = (float(b) for b in bracket)
    if not (field.lo <= lo < hi <= field.hi):
        raise ValueError(
            f"bracket: {bracket}; needs {field.lo} <= lo < hi <= {field.hi} {field.unit} "
            f"(column {column!r})"
        )
    if isinstance(rounds, bool) or int(rounds) < 1 or isinstance(points, bool) or int(points) < 1:
        raise ValueError(f"rounds, points: {rounds!r}, {points!r}; both must be integers >= 1")
    runs = [float(lo), float(hi)]
    edges = liftoff([{**case, column: v} for v in runs], rest_settings=rest_settings, flight=False)
    evaluations = 2
    if bool(edges["lifted"].iloc[0]):
        return dict(threshold=lo, lo=lo, hi=lo, evaluations=evaluations)
    if not bool(edges["lifted"].iloc[1]):
        return dict(threshold=float("nan"), lo=lo, hi=hi, evaluations=evaluations)
    for _ in range(int(rounds)):
        grid = np.linspace(lo, hi, int(points) + 2)[1:-1]
        res = liftoff(
            [{**case, column: float(v)} for v in grid], rest_settings=rest_settings, flight=False
        )
        evaluations += len(grid)
        lifted = res["lifted"].to_numpy(bool)
        first = int(np.argmax(lifted)) if lifted.any() else len(grid)
        lo, hi = (
            (float(grid[first - 1]) if first > 0 else lo),
            (float(grid[first]) if first < len(grid) else hi),
        )
    return dict(threshold=hi, lo=lo, hi=hi, evaluations=evaluations)
