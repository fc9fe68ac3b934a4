"""Sweep specification files (TOML): a base case plus grids, zipped lists and random samples.

.. code-block:: toml

    name = "quickstart"
    [base]                      # any case field; quantities with units
    missile = "pipe12"
    vmax = "225 mph"
    [grid]                      # Cartesian product
    vmax = ["150 mph", "225 mph", "300 mph"]
    [zip]                       # lists of equal length, varied together
    z0 = ["10 ft", "40 ft"]
    pitch = ["0 deg", "45 deg"]
    [random]                    # seeded sampling
    n = 100
    seed = 1
    method = "lhs"              # uniform | lhs (Latin hypercube) ; per field: normal
    yaw = { low = "0 deg", high = "360 deg" }
    q0 = { mean = "0 rpm", std = "10 rpm", dist = "normal" }
    [placement]                 # storm centre from the release point (Section IV-B4)
    azimuth = "0 deg"           # or in [grid]/[zip]/[random] as "azimuth"
    distance = "0.0999 mi"
    [output]
    path = "out/quickstart.parquet"   # relative to the spec file's folder, inside it
    [limits]                    # optional: raise the size limits (see below)
    max_cases = 20000000
    max_memory_gb = 4

Combination: grid x zip x random (each present part multiplies the case count), in that
order with the last part varying fastest (case index i = (g * n_zip + z) * n_random + r;
within the grid, the keys in sorted order, the last fastest). A field may vary in only
one of [grid], [zip], [random]; a varying section overrides [base]. ``azimuth`` /
``distance`` (in [placement] or varying) set x_tc0, y_tc0 and may not be combined with
``xtc0`` / ``ytc0`` given elsewhere; a missing distance is the default 0.0999 mi, a
missing azimuth 0.

Placement (report Section IV-B4, Fig. 4-5): ``azimuth`` is the direction of the release
point as seen from the storm centre, measured from **south**, increasing
**counter-clockwise** (south -> east -> north -> west) for the report's east-moving storm;
azimuth 0 = release point due south of the centre (the report's "azimuth 0 deg"), so the
centre is at (x_tc0, y_tc0) = d (-sin az, cos az). Azimuth 90 deg puts the release point
due east of the centre, where the swirl blows north and the pipe (yaw 90, N-S axis) sees
the wind nearly along its axis — the report's speed minimum near 90 deg — and 180 deg due
north, where swirl and translation oppose (the report's minimum range near 180 deg).

**Streaming expansion.** :func:`plan_spec` checks every value of the spec and counts the
cases *before* anything is expanded; the result, a :class:`CaseSpace`, produces the
cases of any index range on demand (:meth:`CaseSpace.frame`), so a sweep of 10^7 cases
never holds more than a block of them. Random samples are counter-based, so case i is the
same whichever chunk asks for it: uniform and normal values of field ``k`` at sample r
come from block r // 4096 of a PCG64 stream seeded by (seed, crc32(k), block); Latin
hypercube strata are a keyed Feistel permutation of 0..n-1 (cycle-walking), with the
jitter from a second such stream.

**Limits** (:class:`Limits`). A spec may expand to at most ``max_cases`` cases (default
10^7) and the case data the sweep process holds at once (validation block, chunks in
flight, a collected result) is estimated at :data:`BYTES_PER_ROW` per case and may not
exceed ``max_memory_gb`` (default 2 GB); :func:`expand_spec`, which returns every case as
a dict, is held to the same memory limit at :data:`BYTES_PER_CASE_DICT` per case. Above a
limit: SpecError with the count and the estimate, before anything is allocated. Raise
them with ``[limits]`` or ``tmjax sweep --max-cases N --max-memory-gb X``. (The JAX
runtime, ~1.4 GB per process, measured, is not counted: it does not grow with N.) A spec
file may be at most 1 MiB.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
import zlib
from pathlib import Path

import numpy as np

from .cases import FIELD_BY_NAME, FIELDS, CaseError, in_range, normalise_columns, range_text
from .units import UnitError, _show, to_si

__all__ = [
    "SpecError",
    "Limits",
    "CaseSpace",
    "ListCases",
    "load_spec",
    "plan_spec",
    "expand_spec",
    "spec_hash",
    "spec_sha256",
    "output_path",
]

_SECTIONS = {
    "name",
    "description",
    "base",
    "grid",
    "zip",
    "random",
    "placement",
    "solver",
    "output",
    "limits",
}
_PLACEMENT = ("azimuth", "distance")
_DIST_KEYS = {"uniform": ("low", "high"), "normal": ("mean", "std")}
_OUTPUT_KEYS = ("path",)
_LIMIT_KEYS = ("max_cases", "max_memory_gb")
_TABLES = ("base", "grid", "zip", "random", "placement", "solver", "output", "limits")

#: Largest spec file read (bytes).
MAX_SPEC_BYTES = 1 << 20
#: Estimated bytes per case row held in memory (normalised inputs + outputs, measured
#: 406 B with pandas, rounded up for temporary copies).
BYTES_PER_ROW = 1024
#: Estimated bytes per case of :func:`expand_spec`'s list of dicts (measured ~424 B for
#: seven keys, rounded up).
BYTES_PER_CASE_DICT = 1024
#: Cases validated (and hashed) at a time by :meth:`CaseSpace.check`.
VALIDATION_BLOCK = 1 << 16
#: Samples per counter-based random block.
_RANDOM_BLOCK = 4096


class SpecError(ValueError):
    """A sweep spec is invalid (the message names the key)."""


@dataclasses.dataclass(frozen=True)
class Limits:
    """Size limits of a sweep (module docstring): case count and case-data memory."""

    max_cases: int = 10_000_000
    max_memory_gb: float = 2.0

    def __post_init__(self):
        if (
            isinstance(self.max_cases, bool)
            or not isinstance(self.max_cases, int)
            or not 1 <= self.max_cases <= 10**12
        ):
            raise SpecError(f"max_cases: {_show(self.max_cases)}; must be an integer in [1, 1e12]")
        m = self.max_memory_gb
        if isinstance(m, bool) or not isinstance(m, int | float) or not 0 < m <= 1e6:
            raise SpecError(f"max_memory_gb: {_show(m)}; must be a number in (0, 1e6]")

    @property
    def max_bytes(self) -> float:
        return self.max_memory_gb * 1e9

    def check_count(self, n: int, how: str = "") -> None:
        if n > self.max_cases:
            count = f"{n:,}" if n < 10**15 else f"{n:.4g}"
            raise SpecError(
                f"the spec expands to {count} cases{how}, above the limit of "
                f"{self.max_cases:,} (raise it with --max-cases or [limits] max_cases)"
            )

    def check_memory(self, nbytes: float, what: str) -> None:
        if nbytes > self.max_bytes:
            raise SpecError(
                f"{what} would hold an estimated {nbytes / 1e9:.3g} GB of case data, "
                f"above the limit of {self.max_memory_gb:g} GB (raise it with "
                "--max-memory-gb or [limits] max_memory_gb)"
            )


def read_toml(path) -> dict:
    """Parse a TOML spec file; SpecError if it is missing, too large or not valid TOML."""
    p = Path(path)
    if p.exists() and not p.is_dir() and not p.is_file():  # a FIFO or device would block
        raise SpecError(f"{path}: not a regular file")
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_SPEC_BYTES + 1)
    except FileNotFoundError:
        raise SpecError(f"spec file not found: {path}") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, not a spec file") from None
    except OSError as exc:
        raise SpecError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(data) > MAX_SPEC_BYTES:
        raise SpecError(f"{path}: larger than {MAX_SPEC_BYTES} bytes; not a spec file")
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: invalid TOML ({exc})") from None
    except RecursionError:
        raise SpecError(f"{path}: invalid TOML (nested too deeply)") from None


def centre_from_placement(azimuth_deg, distance):
    """(x_tc0, y_tc0) [m] of the storm centre from the release point's azimuth [deg] and
    distance [m] (the convention of the module docstring): d (-sin az, cos az)."""
    az = np.deg2rad(azimuth_deg)
    return -distance * np.sin(az), distance * np.cos(az)


def placement_from_centre(xtc0, ytc0):
    """Inverse of :func:`centre_from_placement`: (azimuth [deg], distance [m])."""
    return np.degrees(np.arctan2(-xtc0, ytc0)), np.hypot(xtc0, ytc0)


def spec_sha256(path) -> str:
    """SHA-256 (hex) of the spec file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def spec_hash(path) -> str:
    """The first 16 hex digits of :func:`spec_sha256` (file metadata ``spec_sha256_16``)."""
    return spec_sha256(path)[:16]


def _check_solver(solver: dict) -> None:
    """[solver]: keys are :class:`tmjax.solver.settings.SolverSettings` fields; values it
    accepts."""
    from .solver.settings import SolverSettings

    valid = sorted(f.name for f in dataclasses.fields(SolverSettings))
    for key in solver:
        if key not in valid:
            raise SpecError(f"[solver] {key!r}: unknown setting; valid: {valid}")
    try:
        SolverSettings(**solver)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"[solver] {exc}") from None


def limits_of(spec: dict, *, max_cases=None, max_memory_gb=None) -> Limits:
    """The spec's [limits] with command-line overrides (None: keep the spec's/default)."""
    raw = dict(spec.get("limits", {}))
    if max_cases is not None:
        raw["max_cases"] = max_cases
    if max_memory_gb is not None:
        raw["max_memory_gb"] = max_memory_gb
    try:
        return Limits(**raw)
    except SpecError as exc:
        raise SpecError(f"[limits] {exc}") from None


def output_path(spec: dict, spec_path) -> Path | None:
    """The spec's ``[output] path`` resolved against the spec file's folder (None if unset).

    A spec may come from someone else, so its path must stay inside that folder: absolute
    paths and paths that leave it (``..``, symbolic links pointing out) are a SpecError.
    """
    raw = spec.get("output", {}).get("path")
    if raw is None:
        return None
    if not isinstance(raw, str) or not raw.strip() or "\x00" in raw:
        raise SpecError(f"[output] path: expected a relative file path, got {_show(raw)}")
    rel = Path(raw)
    if rel.is_absolute() or rel.drive or raw.startswith("~"):
        raise SpecError(
            f"[output] path: {_show(raw)} is absolute; a spec's output path must be "
            "relative to the spec's folder (use -o for another place)"
        )
    folder = Path(spec_path).resolve().parent
    target = (folder / rel).resolve()
    if not target.is_relative_to(folder) or target == folder:
        raise SpecError(
            f"[output] path: {_show(raw)} leaves the spec's folder {folder}; a spec "
            "may only write inside its own folder (use -o for another place)"
        )
    return target


def load_spec(path) -> dict:
    """Read and check the structure of a spec file (sections, [solver], [output], [limits]).

    The cases themselves are checked by :func:`plan_spec`. Raises SpecError (the message
    names the section and key).
    """
    spec = read_toml(path)
    check_structure(spec)
    output_path(spec, path)
    return spec


def check_structure(spec: dict) -> None:
    """The section-level checks of :func:`load_spec` on a parsed spec."""
    unknown = set(spec) - _SECTIONS
    if unknown:
        raise SpecError(f"unknown key(s) {sorted(map(_show, unknown))}; valid: {sorted(_SECTIONS)}")
    for key in _TABLES:
        if key in spec and not isinstance(spec[key], dict):
            raise SpecError(f"[{key}]: expected a table ([{key}] section), got {_show(spec[key])}")
    for key in ("name", "description"):
        if key in spec and not isinstance(spec[key], str):
            raise SpecError(f"{key}: expected a string, got {_show(spec[key])}")
    for key in spec.get("output", {}):
        if key not in _OUTPUT_KEYS:
            raise SpecError(f"[output] {key!r}: unknown key; valid: {list(_OUTPUT_KEYS)}")
    if "path" in spec.get("output", {}) and not isinstance(spec["output"]["path"], str):
        raise SpecError("[output] path: expected a string")
    for key in spec.get("limits", {}):
        if key not in _LIMIT_KEYS:
            raise SpecError(f"[limits] {key!r}: unknown key; valid: {list(_LIMIT_KEYS)}")
    limits_of(spec)
    _check_solver(spec.get("solver", {}))


def _check_field(key, section):
    if key not in FIELD_BY_NAME and key not in _PLACEMENT:
        raise SpecError(
            f"[{section}] {_show(key)}: unknown case field; valid: "
            f"{sorted(FIELD_BY_NAME) + list(_PLACEMENT)}"
        )


def _si(key, value, section, *, check_range=True):
    """One spec value of field ``key`` in SI (strings for string fields), range-checked."""
    if key in _PLACEMENT:
        kind = "angle" if key == "azimuth" else "length"
        try:
            v = to_si(value, kind, field=f"[{section}] {key}")
        except UnitError as exc:
            raise SpecError(str(exc)) from None
        if key == "distance" and check_range and not 0 <= v <= 1e5:
            raise SpecError(
                f"[{section}] distance: {_show(value)} = {v:g} m outside the allowed "
                "range [0, 100000] m"
            )
        return v
    field = FIELD_BY_NAME[key]
    if field.kind == "string":
        if not isinstance(value, str):
            raise SpecError(f"[{section}] {key}: expected a string, got {_show(value)}")
        return value
    if key == "dof":
        if isinstance(value, bool) or value not in (3, 6, "3", "6"):
            raise SpecError(f"[{section}] dof: {_show(value)}; valid: [3, 6]")
        return int(value)
    try:
        v = to_si(value, field.kind, field=f"[{section}] {key}")
    except UnitError as exc:
        raise SpecError(f"{exc}; allowed: {range_text(field)}") from None
    if check_range and not in_range(field, v):
        raise SpecError(
            f"[{section}] {key}: {_show(value)} = {v:g} {field.unit} outside the "
            f"allowed range {range_text(field)}"
        )
    return v


def _values_array(values: list):
    """A list of SI values as a float array, or an object array for strings."""
    if all(isinstance(v, str) for v in values):
        return np.array(values, dtype=object)
    return np.asarray(values, dtype=float)


# ---- counter-based random numbers --------------------------------------------------------


def _mix64(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _permutation(r: np.ndarray, n: int, key: np.ndarray) -> np.ndarray:
    """pi(r) for a keyed pseudo-random permutation pi of 0..n-1 (4-round Feistel network on
    the next even number of bits, cycle-walking back into [0, n))."""
    bits = max(2, (n - 1).bit_length())
    bits += bits % 2
    half = np.uint64(bits // 2)
    mask = np.uint64((1 << (bits // 2)) - 1)
    nn = np.uint64(n)

    def feistel(x):
        left, right = x >> half, x & mask
        for k in key:
            left, right = right, left ^ (_mix64(right ^ k) & mask)
        return (left << half) | right

    y = feistel(np.asarray(r, dtype=np.uint64))
    out = y >= nn
    while out.any():  # terminates: the Feistel map is a permutation of [0, 2^bits)
        y[out] = feistel(y[out])
        out = y >= nn
    return y.astype(np.int64)


def _stream(seed: int, name: str, stream: int, r: np.ndarray, kind: str) -> np.ndarray:
    """Sample r (int64 array) of the counter-based stream (seed, field name, stream)."""
    out = np.empty(len(r), dtype=float)
    blocks = r // _RANDOM_BLOCK
    tag = zlib.crc32(name.encode())
    for b in np.unique(blocks):
        sel = blocks == b
        seq = np.random.SeedSequence([seed, tag, stream, int(b)])
        rng = np.random.Generator(np.random.PCG64(seq))
        block = (
            rng.random(_RANDOM_BLOCK) if kind == "uniform" else rng.standard_normal(_RANDOM_BLOCK)
        )
        out[sel] = block[r[sel] % _RANDOM_BLOCK]
    return out


# ---- parts of a spec ---------------------------------------------------------------------


class _Grid:
    def __init__(self, grid: dict):
        self.keys = sorted(grid)
        for k in self.keys:
            _check_field(k, "grid")
            if not isinstance(grid[k], list) or not grid[k]:
                raise SpecError(f"[grid] {k}: expected a non-empty list")
        self.values = [_values_array([_si(k, v, "grid") for v in grid[k]]) for k in self.keys]
        self.size = math.prod(len(v) for v in self.values)
        self.shape = " x ".join(str(len(v)) for v in self.values)

    def columns(self, idx: np.ndarray) -> dict:
        out = {}
        for k, vals in zip(reversed(self.keys), reversed(self.values), strict=True):
            idx, digit = np.divmod(idx, len(vals))
            out[k] = vals[digit]
        return out


class _Zip:
    def __init__(self, zipped: dict):
        lengths = {k: len(v) if isinstance(v, list) else -1 for k, v in zipped.items()}
        if len(set(lengths.values())) != 1 or -1 in lengths.values() or 0 in lengths.values():
            raise SpecError(
                f"[zip]: all entries must be non-empty lists of equal length, got {lengths}"
            )
        for k in zipped:
            _check_field(k, "zip")
        self.keys = list(zipped)
        self.values = [_values_array([_si(k, v, "zip") for v in zipped[k]]) for k in self.keys]
        self.size = next(iter(lengths.values()))

    def columns(self, idx: np.ndarray) -> dict:
        return {k: v[idx] for k, v in zip(self.keys, self.values, strict=True)}


class _Random:
    def __init__(self, rnd: dict):
        n = rnd.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
            raise SpecError(f"[random] n: required positive integer, got {_show(n)}")
        seed = rnd.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise SpecError(f"[random] seed: expected an integer in [0, 2^63), got {_show(seed)}")
        method = rnd.get("method", "uniform")
        if method not in ("uniform", "lhs"):
            raise SpecError(f"[random] method: {_show(method)}; valid: ['uniform', 'lhs']")
        self.size, self.seed, self.method = n, seed, method
        self.fields = []  # (key, dist, a, b)
        for k, v in sorted((k, v) for k, v in rnd.items() if k not in ("n", "seed", "method")):
            _check_field(k, "random")
            if k in FIELD_BY_NAME and (FIELD_BY_NAME[k].kind == "string" or k == "dof"):
                raise SpecError(f"[random] {k}: not a continuous field (use [grid] or [zip])")
            if not isinstance(v, dict):
                raise SpecError(f"[random] {k}: expected a table like {{ low = ..., high = ... }}")
            dist = v.get("dist", "normal" if "mean" in v else "uniform")
            if dist not in _DIST_KEYS:
                raise SpecError(f"[random] {k}: dist {_show(dist)}; valid: ['uniform', 'normal']")
            extra = set(v) - set(_DIST_KEYS[dist]) - {"dist"}
            if extra:
                raise SpecError(
                    f"[random] {k}: unknown key(s) {sorted(map(_show, extra))} for "
                    f"dist {dist!r}; valid: {sorted(_DIST_KEYS[dist]) + ['dist']}"
                )
            if dist == "uniform":
                if "low" not in v or "high" not in v:
                    raise SpecError(f"[random] {k}: uniform needs 'low' and 'high'")
                lo, hi = _si(k, v["low"], "random"), _si(k, v["high"], "random")
                if not hi > lo:
                    raise SpecError(f"[random] {k}: high must exceed low")
                self.fields.append((k, dist, lo, hi))
            else:
                if "mean" not in v or "std" not in v:
                    raise SpecError(f"[random] {k}: normal needs 'mean' and 'std'")
                mean = _si(k, v["mean"], "random")
                std = _si(k, v["std"], "random", check_range=False)
                if not std > 0:
                    raise SpecError(f"[random] {k}: std must be positive")
                self.fields.append((k, dist, mean, std))

    def columns(self, idx: np.ndarray) -> dict:
        out = {}
        for k, dist, a, b in self.fields:
            if dist == "normal":
                out[k] = a + b * _stream(self.seed, k, 0, idx, "normal")
                continue
            if self.method == "lhs":
                key = np.random.SeedSequence(
                    [self.seed, zlib.crc32(k.encode()), 2, self.size]
                ).generate_state(4, dtype=np.uint64)
                u = (
                    _permutation(idx, self.size, key) + _stream(self.seed, k, 1, idx, "uniform")
                ) / self.size
            else:
                u = _stream(self.seed, k, 0, idx, "uniform")
            out[k] = a + (b - a) * u
        return out


class CaseSpace:
    """The cases of a spec, expanded lazily (see the module docstring).

    ``len(space)`` is known before anything is expanded; :meth:`columns`, :meth:`frame`
    and :meth:`cases` give the cases of an index range. Build with :func:`plan_spec`.
    """

    def __init__(self, spec: dict):
        base = dict(spec.get("base", {}))
        for k in base:
            _check_field(k, "base")
        self.base = {k: _si(k, v, "base") for k, v in base.items()}
        for k in spec.get("placement", {}):
            if k not in _PLACEMENT:
                raise SpecError(f"[placement] {_show(k)}: unknown key; valid: {list(_PLACEMENT)}")
        self.placement = {k: _si(k, v, "placement") for k, v in spec.get("placement", {}).items()}
        self.parts = []
        if spec.get("grid"):
            self.parts.append(("grid", _Grid(spec["grid"])))
        if spec.get("zip"):
            self.parts.append(("zip", _Zip(spec["zip"])))
        if "random" in spec:
            self.parts.append(("random", _Random(spec["random"])))
        seen: dict = {}
        for section, part in self.parts:
            keys = part.keys if section != "random" else [f[0] for f in part.fields]
            for k in keys:
                if k in seen:
                    raise SpecError(
                        f"[{section}] {k}: also varied in [{seen[k]}]; a field may "
                        "vary in one section only"
                    )
                seen[k] = section
        self.varying = seen
        for k in _PLACEMENT:
            if k in self.base:
                raise SpecError(f"[base] {k}: a placement key; give it in [placement]")
        keys = set(self.base) | set(self.placement) | set(seen)
        self.placed = bool(keys & set(_PLACEMENT))
        if self.placed and keys & {"xtc0", "ytc0"}:
            given = sorted(keys & {"xtc0", "ytc0"})
            raise SpecError(
                f"{given}: the storm centre is given twice (also by azimuth/distance); "
                "give either xtc0/ytc0 or the placement"
            )
        self.keys = [k for k in dict.fromkeys([*self.base, *self.placement, *seen])]
        self.size = math.prod(p.size for _, p in self.parts)

    def __len__(self) -> int:
        return self.size

    def describe(self) -> str:
        """How the count comes about, e.g. " (grid 7 x 2 x zip 6 x random 100)"."""
        pieces = [f"{s} {p.shape}" if s == "grid" else f"{s} {p.size}" for s, p in self.parts]
        return f" ({' x '.join(pieces)})" if pieces else ""

    def columns(self, start: int, stop: int) -> dict:
        """Raw SI columns of cases start..stop-1 (only the fields the spec sets)."""
        if not 0 <= start <= stop <= self.size:
            raise IndexError(f"case range {start}..{stop} outside 0..{self.size}")
        n = stop - start
        idx = np.arange(start, stop, dtype=np.int64)
        cols = {}
        for k, v in self.base.items():
            cols[k] = [v] * n if isinstance(v, str) else np.full(n, v, dtype=float)
        for k, v in self.placement.items():
            cols[k] = np.full(n, v, dtype=float)
        sizes = [p.size for _, p in self.parts]
        rest = idx
        local = []
        for size in reversed(sizes):
            rest, digit = np.divmod(rest, size)
            local.append(digit)
        for (_, part), digit in zip(self.parts, reversed(local), strict=True):
            for k, v in part.columns(digit).items():
                cols[k] = list(v) if v.dtype == object else v
        if self.placed:
            az = cols.pop("azimuth", np.zeros(n))
            d = cols.pop("distance", np.full(n, FIELD_BY_NAME["ytc0"].default))
            pairs = np.stack([np.asarray(az, float), np.asarray(d, float)], axis=1)
            unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
            xy = np.array(
                [centre_from_placement(float(a), float(b)) for a, b in unique], dtype=float
            )[np.reshape(inverse, -1)]
            cols["xtc0"], cols["ytc0"] = xy[:, 0], xy[:, 1]
        return cols

    def frame(self, start: int, stop: int):
        """Normalised DataFrame (every column, SI, validated) of cases start..stop-1."""
        try:
            return normalise_columns(
                self.columns(start, stop), stop - start, label="case", offset=start
            )
        except CaseError as exc:
            raise SpecError(f"case validation: {exc}") from None

    def cases(self, start: int = 0, stop: int | None = None) -> list[dict]:
        """Cases start..stop-1 as dicts of the fields the spec sets (SI; dof an int)."""
        stop = self.size if stop is None else stop
        cols = self.columns(start, stop)
        out = []
        for i in range(stop - start):
            case = {}
            for k, v in cols.items():
                x = v[i]
                case[k] = x if isinstance(x, str) else (int(x) if k == "dof" else float(x))
            out.append(case)
        return out

    def check(self, block: int = VALIDATION_BLOCK) -> str:
        """Validate every case, block by block (bounded memory); return the expanded-case
        hash: SHA-256 over the normalised columns of each block of VALIDATION_BLOCK cases."""
        return cases_sha256(self, block)


class ListCases:
    """A list of case dicts (or one DataFrame) with the interface of :class:`CaseSpace`."""

    def __init__(self, cases):
        from .cases import normalise_cases

        try:
            self._frame = normalise_cases(cases)
        except CaseError as exc:
            raise SpecError(f"case validation: {exc}") from None
        self._cases = cases if isinstance(cases, list) else None
        self.size = len(self._frame)

    def __len__(self) -> int:
        return self.size

    def frame(self, start: int, stop: int):
        return self._frame.iloc[start:stop].reset_index(drop=True)

    def cases(self, start: int = 0, stop: int | None = None) -> list[dict]:
        stop = self.size if stop is None else stop
        if self._cases is not None:
            return list(self._cases[start:stop])
        return self.frame(start, stop).to_dict("records")

    def check(self, block: int = VALIDATION_BLOCK) -> str:
        return cases_sha256(self, block)


def cases_sha256(space, block: int = VALIDATION_BLOCK) -> str:
    """SHA-256 of the normalised cases of ``space`` (validating all of them on the way)."""
    h = hashlib.sha256(f"tmjax-cases/1 n={len(space)}".encode())
    for start in range(0, len(space), block):
        frame = space.frame(start, min(start + block, len(space)))
        for f in FIELDS:
            h.update(f.name.encode() + b"\x00")
            col = frame[f.name]
            if f.kind == "string":
                h.update("\x00".join(col.tolist()).encode() + b"\x01")
            else:
                h.update(np.ascontiguousarray(col.to_numpy(dtype=float)).tobytes())
    return h.hexdigest()


def plan_spec(spec: dict, limits: Limits | None = None) -> CaseSpace:
    """Check every value of ``spec`` and count its cases (nothing expanded): a CaseSpace.

    Raises SpecError for a bad value (naming section and key) or a count above
    ``limits.max_cases`` (default :class:`Limits`; ``limits_of(spec)`` reads [limits]).
    """
    check_structure(spec)
    limits = limits if limits is not None else limits_of(spec)
    space = CaseSpace(spec)
    # the count itself, not len(): a count of 2^63 or more is no Python length, and it is
    # refused here by the limit
    limits.check_count(space.size, space.describe())
    return space


def expand_spec(spec: dict, limits: Limits | None = None) -> list[dict]:
    """The list of case dicts (SI) described by ``spec``; every case validated.

    Eager: the whole list is in memory, so the spec is held to the memory limit at
    :data:`BYTES_PER_CASE_DICT` per case (a sweep streams instead: :func:`plan_spec`).
    """
    limits = limits if limits is not None else limits_of(spec)
    space = plan_spec(spec, limits)
    limits.check_memory(
        len(space) * BYTES_PER_CASE_DICT, f"expanding {len(space):,} cases as a list of dicts"
    )
    space.check()
    return space.cases()
