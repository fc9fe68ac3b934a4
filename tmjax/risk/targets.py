"""Plant targets: boxes and vertical cylinders with named faces, and the clearance event.

A plant layout (TOML, site coordinates: x east, y north, z up, origin at the site
reference point, ground at z = 0):

.. code-block:: toml

    [[box]]
    name = "reactor"                 # unique target name
    centre = ["0 m", "0 m"]          # footprint centre (x, y)
    size = ["40 m", "30 m", "50 m"]  # length along the box's x', width along y', height
    rotation = "0 deg"               # x' from east, counter-clockwise (optional, 0)
    faces = { px = "turbine side" }  # optional labels of the faces px nx py ny roof

    [[cylinder]]
    name = "tank"
    centre = ["60 m", "-20 m"]
    radius = "8 m"
    height = "12 m"

Every target stands on the ground. Box faces: ``px``/``nx`` (+x'/-x'), ``py``/``ny``,
``roof``; their default labels are the 8-point compass direction of the face's outward
normal (``east``, ``north-east``, ...: for rotation 0, px is ``east``, py ``north``)
and ``roof``. Cylinder faces: ``wall``, ``roof``.

**The event** (decision). A trajectory ends at its first contact with a target or the
ground. The solver (``tmjax.solver``) already has one exact event on a scalar height
function of the state (dip detection by the cubic Hermite interpolant of the height and
its time rate, bisection on the dense interpolant and one Newton step on the vector
field; docs/solver.md). The *clearance*

    c(x) = min(z, d_1(x), ..., d_n(x)),

with d_i the signed distance from x to target i (negative inside), is continuous and
positive exactly where the point is outside every target and above the ground, so using it
as that height function makes "first contact with a target or the ground" the same exact
event, without any change to the solver. The target and face hit are read from the
located impact state (:func:`impact_record`): the component of c that is (closest to)
zero there, and, for a box, the face whose slab is the active one of the signed distance.

**Which point is tested** (decision): the body reference point O, the same point as the
ground event of the trajectory model (report TERMIN: G(1) = Z; ``tmjax.api._monitors``),
i.e. the CG for cg_offset = 0. The body's extremities are not tested: a slender body
reaches a wall up to L/2 earlier (0.5-10 m for the report's objects), so hit frequencies of
small targets are lower bounds by about the body's half-length around each target; an
enlarged target (size + L) gives the matching upper bound. Kept so because the ground
impact of the rest of tmjax is defined on O and the reported impact speed is O's.

**Limit of the dip detection.** A step that both enters and leaves a target (a corner
clipped within one step) is seen when the Hermite estimate of its clearance dips below
zero. For a straight pass at speed v through a chord w with step h the estimate's minimum
is a - vh/4 where the true one is a - vh/2: chords w > vh/2 are always seen. With the
default ``dtmax`` 0.05 s and v <= 100 m/s that is w > 2.5 m; the scenario's
``[solver] dtmax`` lowers it (docs/risk.md).

Signed distances: the exact Euclidean signed distance of a box (e.g. Quilez, "distance
functions", and Hart 1996, "Sphere tracing", Visual Computer 12) and of a capped vertical
cylinder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..sweep import SpecError, read_toml
from ..units import UnitError, _show, to_si

__all__ = [
    "TargetError",
    "Target",
    "Layout",
    "load_layout",
    "layout_from_dict",
    "clearance",
    "target_distances",
    "impact_record",
    "BOX_FACES",
    "CYLINDER_FACES",
    "GROUND",
]


class TargetError(ValueError):
    """A plant layout is invalid (the message names the target and the key)."""


#: Face keys of a box and their labels for rotation 0 (rotated: the normal's compass name).
BOX_FACES = {"px": "east", "nx": "west", "py": "north", "ny": "south", "roof": "roof"}
#: Face keys of a vertical cylinder.
CYLINDER_FACES = {"wall": "wall", "roof": "roof"}
#: Name reported for a ground impact (target and face).
GROUND = "ground"
#: Largest target dimension accepted [m] (a 10 km "building" is a unit mistake).
MAX_SIZE = 10_000.0
#: Largest distance of a target from the site origin [m].
MAX_EXTENT = 100_000.0
_KEYS = {
    "box": {"name", "centre", "size", "rotation", "faces"},
    "cylinder": {"name", "centre", "radius", "height", "faces"},
}
#: a tiny constant under square roots: finite derivatives at zero (jvp of the height)
_TINY = 1e-300


@dataclass(frozen=True)
class Target:
    """One target (SI, hashable: it keys the compiled program).

    kind : "box" | "cylinder"; centre : (x, y) of the footprint [m]; size : box
    (length, width, height) [m] or cylinder (radius, radius, height) [m]; rotation : box
    x' axis from east, counter-clockwise [rad]; faces : ((key, label), ...)
    """

    name: str
    kind: str
    centre: tuple
    size: tuple
    rotation: float = 0.0
    faces: tuple = ()

    @property
    def face_labels(self) -> list:
        return [label for _, label in self.faces]

    @property
    def height(self) -> float:
        return self.size[2]


@dataclass(frozen=True)
class Layout:
    """The targets of a plant (hashable; order = target index)."""

    targets: tuple

    @property
    def names(self) -> list:
        return [t.name for t in self.targets]

    def __len__(self) -> int:
        return len(self.targets)

    def face_label(self, target: int, face: int) -> str:
        """Label of face ``face`` of target ``target`` (-1: the ground)."""
        if target < 0:
            return GROUND
        return self.targets[target].face_labels[face]


def _quantity(value, kind: str, where: str, lo: float, hi: float, *, lo_open=True) -> float:
    try:
        v = to_si(value, kind, field=where)
    except UnitError as exc:
        raise TargetError(str(exc)) from None
    ok = (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        unit = {"length": "m", "angle": "deg"}[kind]
        raise TargetError(
            f"{where}: {_show(value)} = {v:g} {unit} outside the allowed range "
            f"{'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}"
        )
    return v


def _pair(value, where: str) -> tuple:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise TargetError(f"{where}: expected [x, y] (two lengths), got {_show(value)}")
    return tuple(
        _quantity(v, "length", f"{where}[{i}]", -MAX_EXTENT, MAX_EXTENT, lo_open=False)
        for i, v in enumerate(value)
    )


def _target(kind: str, raw, index: int) -> Target:
    where = f"{kind}[{index}]"
    if not isinstance(raw, dict):
        raise TargetError(f"{where}: expected a table, got {_show(raw)}")
    unknown = sorted(set(raw) - _KEYS[kind])
    if unknown:
        raise TargetError(f"{where}: unknown key(s) {unknown}; valid: {sorted(_KEYS[kind])}")
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip() or name == GROUND:
        raise TargetError(f"{where}.name: {_show(name)}; a non-empty string other than {GROUND!r}")
    where = f"{kind} {name!r}"
    for key in _KEYS[kind] - {"rotation", "faces"}:
        if key not in raw:
            raise TargetError(f"{where}: missing key {key!r}")
    centre = _pair(raw["centre"], f"{where}.centre")
    if kind == "box":
        size = raw["size"]
        if not isinstance(size, list | tuple) or len(size) != 3:
            raise TargetError(f"{where}.size: expected [length, width, height], got {_show(size)}")
        size = tuple(
            _quantity(v, "length", f"{where}.size[{i}]", 0.0, MAX_SIZE) for i, v in enumerate(size)
        )
        rotation = math.radians(
            _quantity(
                raw.get("rotation", 0.0), "angle", f"{where}.rotation", -360.0, 360.0, lo_open=False
            )
        )
        defaults = BOX_FACES
    else:
        radius = _quantity(raw["radius"], "length", f"{where}.radius", 0.0, MAX_SIZE)
        height = _quantity(raw["height"], "length", f"{where}.height", 0.0, MAX_SIZE)
        size, rotation, defaults = (radius, radius, height), 0.0, CYLINDER_FACES
    labels = raw.get("faces", {})
    if not isinstance(labels, dict):
        raise TargetError(f"{where}.faces: expected a table of face labels, got {_show(labels)}")
    bad = sorted(set(labels) - set(defaults))
    if bad:
        raise TargetError(f"{where}.faces: unknown face(s) {bad}; valid: {list(defaults)}")
    for k, v in labels.items():
        if not isinstance(v, str) or not v.strip():
            raise TargetError(f"{where}.faces.{k}: {_show(v)}; a non-empty string")
    if kind == "box":  # default labels: the compass direction of each face's outward normal
        defaults = {
            k: (_compass(rotation + math.radians(a)) if a is not None else d)
            for (k, d), a in zip(defaults.items(), (0, 180, 90, 270, None), strict=True)
        }
    faces = tuple((k, labels.get(k, d)) for k, d in defaults.items())
    return Target(name=name, kind=kind, centre=centre, size=size, rotation=rotation, faces=faces)


_COMPASS = (
    "east",
    "north-east",
    "north",
    "north-west",
    "west",
    "south-west",
    "south",
    "south-east",
)


def _compass(angle: float) -> str:
    """8-point compass name of a horizontal direction (angle from east, counter-clockwise
    [rad]); a direction exactly between two points takes the counter-clockwise one."""
    return _COMPASS[int(math.floor(math.degrees(angle) / 45.0 + 0.5)) % 8]


def layout_from_dict(raw: dict, *, where: str = "targets") -> Layout:
    """A :class:`Layout` from the parsed TOML tables ``box`` and ``cylinder`` (lists)."""
    if not isinstance(raw, dict):
        raise TargetError(f"{where}: expected a table with [[box]] / [[cylinder]] entries")
    unknown = sorted(set(raw) - {"box", "cylinder"})
    if unknown:
        raise TargetError(f"{where}: unknown key(s) {unknown}; valid: ['box', 'cylinder']")
    targets = []
    for kind in ("box", "cylinder"):
        entries = raw.get(kind, [])
        if not isinstance(entries, list):
            raise TargetError(f"{where}.{kind}: expected an array of tables ([[{kind}]])")
        targets += [_target(kind, e, i) for i, e in enumerate(entries)]
    if not targets:
        raise TargetError(f"{where}: no targets (give at least one [[box]] or [[cylinder]])")
    names = [t.name for t in targets]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise TargetError(f"{where}: duplicate target name(s) {dup}")
    return Layout(tuple(targets))


def load_layout(path) -> Layout:
    """Read a layout TOML file (module docstring)."""
    path = Path(path)
    try:  # the sweep specs' reader: refuses FIFOs, oversized, binary and invalid files
        raw = read_toml(path)
    except SpecError as exc:
        raise TargetError(str(exc)) from None
    return layout_from_dict(raw, where=str(path))


# -- geometry (pure JAX; x is a (3,) site position [m]) ---------------------------------------
def _safe_norm(v):
    s = jnp.sum(v * v)
    pos = s > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def _box_local(t: Target, x):
    """Position relative to the box centre (its mid-height) in the box's axes."""
    c, s = math.cos(t.rotation), math.sin(t.rotation)
    dx, dy = x[0] - t.centre[0], x[1] - t.centre[1]
    return jnp.stack([c * dx + s * dy, -s * dx + c * dy, x[2] - 0.5 * t.size[2]])


def _box_distance(t: Target, x):
    """Signed distance to a box [m]: |max(q, 0)| + min(max_i q_i, 0), q = |p| - half size."""
    q = jnp.abs(_box_local(t, x)) - 0.5 * jnp.asarray(t.size)
    return _safe_norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q), 0.0)


def _cylinder_parts(t: Target, x):
    dx, dy = x[0] - t.centre[0], x[1] - t.centre[1]
    rho = _safe_norm(jnp.stack([dx, dy]))
    return rho - t.size[0], jnp.abs(x[2] - 0.5 * t.size[2]) - 0.5 * t.size[2], dx, dy, rho


def _cylinder_distance(t: Target, x):
    """Signed distance to a capped vertical cylinder [m]."""
    dr, dz, *_ = _cylinder_parts(t, x)
    outside = _safe_norm(jnp.stack([jnp.maximum(dr, 0.0), jnp.maximum(dz, 0.0)]))
    return outside + jnp.minimum(jnp.maximum(dr, dz), 0.0)


def target_distances(layout: Layout, x):
    """(n,) signed distances [m] from the site position ``x`` to every target (< 0 inside)."""
    return jnp.stack(
        [
            _box_distance(t, x) if t.kind == "box" else _cylinder_distance(t, x)
            for t in layout.targets
        ]
    )


def clearance(layout: Layout, x, margin=0.0):
    """min(z, distance to every target - margin) [m]: the height function of the event.

    ``margin`` [m] (>= 0) inflates every target by a ball of that radius (its signed distance
    minus the radius is the exact distance to the Minkowski sum of a convex target and the
    ball, outside it): with the body's bounding radius, the first contact of the body
    reference point with the inflated targets comes no later than any contact of the body
    itself (docs/risk.md, "Body extent: the upper bound"). 0: the reference point's contact."""
    return jnp.minimum(x[2], jnp.min(target_distances(layout, x)) - margin)


def _box_face(t: Target, x):
    """(face index, outward unit normal (3,)) of the box face nearest the point's slab."""
    p = _box_local(t, x)
    q = jnp.abs(p) - 0.5 * jnp.asarray(t.size)
    axis = jnp.argmax(q)  # the active slab of the signed distance (a corner: the largest)
    sign = jnp.where(p[axis] >= 0.0, 1.0, -1.0)
    # face index: px 0, nx 1, py 2, ny 3, roof 4 (the floor, z' < 0, is the ground)
    face = jnp.where(axis == 2, 4, 2 * axis + jnp.where(sign > 0, 0, 1))
    c, s = math.cos(t.rotation), math.sin(t.rotation)
    normals = jnp.array([[c, s, 0.0], [-c, -s, 0.0], [-s, c, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0]])
    return face, normals[face]


def _cylinder_face(t: Target, x):
    dr, dz, dx, dy, rho = _cylinder_parts(t, x)
    roof = dz > dr
    radial = jnp.stack([dx, dy, 0.0 * dx]) / jnp.where(rho > 0.0, rho, 1.0)
    return jnp.where(roof, 1, 0), jnp.where(roof, jnp.array([0.0, 0.0, 1.0]), radial)


def impact_record(layout: Layout, x, v, axis=None, mass=None, margin=0.0) -> dict:
    """What was hit and how, at the located impact (site position ``x`` [m], velocity
    ``v`` [m/s], optional body long axis ``axis`` (3,) (inertial unit vector) and mass
    [kg]).

    Returns target (index; -1 = ground), face (index into the target's faces; 0 for the
    ground), the outward face normal n, normal_speed = -v.n [m/s] (> 0 into the face),
    tangential_speed = |v - (v.n) n| [m/s], impact_angle = angle between -v and n [deg]
    (0 = head-on, 90 = grazing), axis_angle = angle between the body axis and the face
    normal folded to [0, 90] deg (0 = end-on, 90 = side-on; NaN without ``axis``),
    momentum = m |v| [kg m/s], normal_momentum = m v_n, kinetic_energy = m |v|^2 / 2 [J]
    (translation of the reference point; NaN without ``mass``). ``margin``: as
    :func:`clearance` (the target whose inflated distance is the smallest; its face is the
    one whose slab is active at the point, its normal the face's).
    """
    parts = jnp.concatenate([x[2:3], target_distances(layout, x) - margin])
    hit = jnp.argmin(parts)
    faces, normals = [jnp.asarray(0)], [jnp.array([0.0, 0.0, 1.0])]
    for t in layout.targets:
        f, n = _box_face(t, x) if t.kind == "box" else _cylinder_face(t, x)
        faces.append(f)
        normals.append(n)
    face = jnp.stack(faces)[hit]
    n = jnp.stack(normals)[hit]
    vn = jnp.dot(v, n)
    speed = _safe_norm(v)
    tangential = _safe_norm(v - vn * n)
    angle = jnp.degrees(jnp.arctan2(tangential, -vn))
    if axis is None:
        axis_angle = jnp.nan * speed
    else:
        cos = jnp.abs(jnp.dot(axis, n)) / jnp.maximum(_safe_norm(axis), _TINY)
        axis_angle = jnp.degrees(jnp.arccos(jnp.clip(cos, 0.0, 1.0)))
    m = jnp.nan * speed if mass is None else mass
    return {
        "target": hit - 1,
        "face": face,
        "normal_x": n[0],
        "normal_y": n[1],
        "normal_z": n[2],
        "normal_speed": -vn,
        "tangential_speed": tangential,
        "impact_angle": angle,
        "axis_angle": axis_angle,
        "momentum": m * speed,
        "normal_momentum": -m * vn,
        "kinetic_energy": 0.5 * m * speed * speed,
    }


def footprint_distance(layout: Layout, xy: np.ndarray, z: np.ndarray) -> np.ndarray:
    """NumPy: clearance of the points (N, 2) at heights (N,) [m] (release checks)."""

    pts = jnp.concatenate(
        [jnp.asarray(xy, dtype=float), jnp.asarray(z, dtype=float)[:, None]], axis=1
    )
    return np.asarray(_footprint_program(layout)(pts))


@lru_cache(maxsize=16)
def _footprint_program(layout: Layout):
    import jax

    return jax.jit(jax.vmap(lambda p: jnp.min(target_distances(layout, p))))
