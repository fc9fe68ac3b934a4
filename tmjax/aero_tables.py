"""Measured static aerodynamic coefficient tables (report Appendix C and Table 4-7).

The numbers live in ``tmjax/data/aero/<TABLE>.csv`` with a provenance sidecar
``<TABLE>.toml`` (source table and OCR line range, configuration, Reynolds regime, ground
height, reference area/length, moment centre, angle convention, and a log of every OCR
correction with the printed and the corrected value). The schema is
``tmjax/data/aero/SCHEMA.md``.

:func:`load_table` validates a table and returns an immutable :class:`CoefficientTable`:

* the angle grid is strictly increasing and inside [0, 90] deg;
* every value is finite (no blank cells);
* symmetry zeros hold where the physics forces them (side force and yawing moment of a
  cylinder, and of a plank at tunnel roll 0 or 90 deg, vanish at 0 and 90 deg);
* every logged correction matches the CSV (the printed value stays visible in the log).

Anything malformed raises :class:`AeroTableError` naming the file, row and column.

Interpolation (used by :mod:`tmjax.aerodynamics`) is linear in the pitch angle and the
roll angle, the report program's defaults (IPA = IPP = 2, Appendix D card h); there is
no extrapolation: the tables span the whole octant [0, 90] deg, and the symmetry mapping
brings every attitude into it.
"""

from __future__ import annotations

import csv
import math
import tomllib
from functools import cache
from importlib import resources
from pathlib import Path

import equinox as eqx
import numpy as np

__all__ = [
    "AeroTableError",
    "CoefficientTable",
    "TableInfo",
    "available_tables",
    "load_table",
    "table_info",
    "COEFFICIENT_COLUMNS",
]

#: Canonical coefficient column names (SCHEMA.md).
COEFFICIENT_COLUMNS = ("CL", "CD", "CS", "CY", "Cm", "Cn", "Croll", "Xcp_L")
_ANGLE_COLUMNS = ("phi_deg", "alpha_deg")
#: Columns that must vanish at 0 and 90 deg for an axisymmetric body or a plank swept in
#: one of its symmetry planes (the report: "where coefficients were known to be zero
#: because of flow field symmetry, the curves were forced through the zero points").
_SYMMETRY_ZERO_COLUMNS = ("CS", "Cn")
_ZERO_TOL = 5e-4


class AeroTableError(ValueError):
    """A coefficient table file is malformed (message names file, row and column)."""


class TableInfo(eqx.Module):
    """Provenance of one report table (the parsed sidecar), static metadata only."""

    table: str = eqx.field(static=True)
    status: str = eqx.field(static=True)
    metadata: dict = eqx.field(static=True)

    @property
    def corrections(self) -> list:
        return list(self.metadata.get("corrections", []))


class CoefficientTable(eqx.Module):
    """A validated coefficient table (immutable pytree of float arrays).

    Attributes
    ----------
    table : str (static)  report table id, e.g. ``"C-10"`` or ``"4-7"``
    columns : tuple[str] (static)  coefficient names, canonical (SCHEMA.md)
    alpha_deg : numpy array (n,)  pitch/yaw sweep angle [deg]
    phi_deg : array (m,)  roll angle of each block [deg] (one block → shape (1,))
    values : array (m, n, k)  coefficients, dimensionless (Xcp_L: fraction of L)
    info : TableInfo (static)
    """

    table: str = eqx.field(static=True)
    columns: tuple = eqx.field(static=True)
    alpha_deg: np.ndarray
    phi_deg: np.ndarray
    values: np.ndarray
    info: TableInfo = eqx.field(static=True)

    def column(self, name: str):
        """Array (m, n) of one coefficient; an unprinted coefficient raises KeyError."""
        if name not in self.columns:
            raise KeyError(
                f"table {self.table} has no column {name!r}; columns: {list(self.columns)}"
            )
        return self.values[..., self.columns.index(name)]

    def column_or_zero(self, name: str):
        """Like :meth:`column`, but a coefficient the table does not print is zero (by symmetry)."""
        if name in self.columns:
            return self.column(name)
        return np.zeros(self.values.shape[:2])


def _frozen(a) -> np.ndarray:
    """Read-only NumPy copy (tables are constants; NumPy keeps them out of any JAX trace)."""
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _data_dir() -> Path:
    return Path(str(resources.files("tmjax") / "data" / "aero"))


def _file_id(table: str) -> str:
    """File stem of a table id: "C-10" → "C-10", "4-7" → "T4-7"."""
    return table if table.startswith(("C-", "T")) else f"T{table}"


def available_tables() -> list[str]:
    """Ids of every table with a sidecar (printed, truncated or missing)."""
    return sorted(p.stem for p in _data_dir().glob("*.toml"))


@cache
def table_info(table: str) -> TableInfo:
    """Parse and return the provenance sidecar of ``table`` (also for missing tables)."""
    path = _data_dir() / f"{_file_id(table)}.toml"
    if not path.exists():
        raise AeroTableError(
            f"no coefficient table {table!r} (looked for {path.name}); "
            f"available: {available_tables()}"
        )
    return read_sidecar(path)


def read_sidecar(path: Path) -> TableInfo:
    """Parse one sidecar file (see SCHEMA.md)."""
    path = Path(path)
    try:
        meta = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise AeroTableError(f"{path.name}: invalid TOML ({exc})") from None
    for key in ("table", "status", "body", "report_lines"):
        if key not in meta:
            raise AeroTableError(f"{path.name}: missing required key {key!r}")
    return TableInfo(table=meta["table"], status=meta["status"], metadata=meta)


def _parse_csv(path: Path):
    with path.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise AeroTableError(f"{path.name}: empty file")
    header = [h.strip() for h in rows[0]]
    unknown = [h for h in header if h not in COEFFICIENT_COLUMNS + _ANGLE_COLUMNS]
    if unknown:
        raise AeroTableError(
            f"{path.name}: unknown column(s) {unknown}; valid: "
            f"{list(_ANGLE_COLUMNS + COEFFICIENT_COLUMNS)}"
        )
    if "alpha_deg" not in header:
        raise AeroTableError(f"{path.name}: missing column 'alpha_deg'")
    data = np.empty((len(rows) - 1, len(header)))
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise AeroTableError(
                f"{path.name}: row {i} has {len(row)} cells, header has {len(header)}"
            )
        for j, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                raise AeroTableError(
                    f"{path.name}: row {i}, column {header[j]!r}: not a number: {cell!r}"
                ) from None
            if not math.isfinite(value):
                raise AeroTableError(
                    f"{path.name}: row {i}, column {header[j]!r}: non-finite value {cell!r}"
                )
            data[i - 2, j] = value
    return header, data


def _check_grid(name, angles, rows, lo=0.0, hi=90.0):
    if np.any(np.diff(angles) <= 0):
        bad = int(np.argmax(np.diff(angles) <= 0)) + 1
        raise AeroTableError(
            f"{name}: row {rows[bad]}, column 'alpha_deg': angles not strictly increasing "
            f"({angles[bad - 1]} then {angles[bad]})"
        )
    if angles[0] < lo or angles[-1] > hi:
        raise AeroTableError(f"{name}: column 'alpha_deg' outside [{lo}, {hi}] deg")


@cache
def load_table(table: str) -> CoefficientTable:
    """Load, validate and return report table ``table`` (e.g. ``"C-10"``, ``"4-7"``).

    Raises
    ------
    AeroTableError
        If the table is missing from the report (``status = "missing"``; the sidecar names
        the substitute), or if its file is malformed (the message names file, row, column).
    """
    return read_table_files(_data_dir() / f"{_file_id(table)}.toml")


def read_table_files(sidecar: Path) -> CoefficientTable:
    """Load and validate a table from its sidecar path (the CSV beside it has the same stem)."""
    sidecar = Path(sidecar)
    info = read_sidecar(sidecar)
    meta = info.metadata
    table = info.table
    stem = sidecar.stem
    if info.status == "missing":
        raise AeroTableError(
            f"table {table} is not printed in the report (status 'missing'); "
            f"substitute: {meta.get('substitute', 'none')} — {meta.get('substitute_reason', '')}"
        )
    path = sidecar.with_suffix(".csv")
    if not path.exists():
        raise AeroTableError(f"{stem}.toml has status {info.status!r} but {path.name} is missing")
    header, data = _parse_csv(path)
    coef_cols = tuple(h for h in header if h in COEFFICIENT_COLUMNS)
    csv_rows = np.arange(2, data.shape[0] + 2)  # 1-based file rows (header is row 1)
    if "phi_deg" in header:
        phis = np.unique(data[:, header.index("phi_deg")])
    else:
        phis = np.array([0.0])
    blocks, alpha_ref = [], None
    for phi in phis:
        sel = (
            data[:, header.index("phi_deg")] == phi
            if "phi_deg" in header
            else np.ones(len(data), bool)
        )
        block = data[sel]
        alpha = block[:, header.index("alpha_deg")]
        _check_grid(path.name, alpha, csv_rows[sel])
        if alpha_ref is None:
            alpha_ref = alpha
        elif alpha.shape != alpha_ref.shape or np.any(alpha != alpha_ref):
            raise AeroTableError(f"{path.name}: roll block phi = {phi} has a different angle grid")
        blocks.append(np.stack([block[:, header.index(c)] for c in coef_cols], -1))
    values = np.stack(blocks, 0)
    # Symmetry zeros (cylinders; planks swept in a symmetry plane).
    symmetric = meta["body"] == "cylinder" or (
        meta["body"] == "plank" and float(meta.get("tunnel_roll_deg", 0.0)) in (0.0, 90.0)
    )
    if symmetric:
        for c in _SYMMETRY_ZERO_COLUMNS:
            if c not in coef_cols:
                continue
            for edge in (0.0, 90.0):
                idx = np.nonzero(alpha_ref == edge)[0]
                if idx.size and abs(values[0, idx[0], coef_cols.index(c)]) > _ZERO_TOL:
                    raise AeroTableError(
                        f"{path.name}: row {idx[0] + 2}, column {c!r}: must vanish at {edge} deg "
                        f"by symmetry, got {values[0, idx[0], coef_cols.index(c)]}"
                    )
    # Correction log consistent with the data.
    for k, corr in enumerate(meta.get("corrections", [])):
        col = corr.get("column")
        if col not in coef_cols:
            # corrections to angle labels or row shifts are recorded without a value cell
            if corr.get("kind") in ("row-shift",) or col in _ANGLE_COLUMNS:
                continue
            raise AeroTableError(f"{stem}.toml: correction {k + 1} names unknown column {col!r}")
        phi = float(corr.get("phi_deg", phis[0]))
        ib = int(np.nonzero(phis == phi)[0][0]) if np.any(phis == phi) else None
        ia = np.nonzero(alpha_ref == float(corr["alpha_deg"]))[0]
        if ib is None or not ia.size:
            raise AeroTableError(
                f"{stem}.toml: correction {k + 1} refers to a missing row "
                f"(alpha {corr['alpha_deg']}, phi {phi})"
            )
        have = values[ib, ia[0], coef_cols.index(col)]
        if not np.isclose(have, float(corr["corrected"]), rtol=0, atol=1e-9):
            raise AeroTableError(
                f"{path.name}: row alpha={corr['alpha_deg']}, column {col!r}: value {have} "
                f"differs from the logged correction {corr['corrected']}"
            )
    return CoefficientTable(
        table=info.table,
        columns=coef_cols,
        alpha_deg=_frozen(alpha_ref),
        phi_deg=_frozen(phis),
        values=_frozen(values),
        info=info,
    )
