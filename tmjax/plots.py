"""Figures for comparison with the report by eye (PNG, matplotlib).

* :func:`wind_figures` — Figs 1-1 (eddy viscosity), 1-2 (u and v at r = r1 near the
  ground) and 2-1 .. 2-3 (u, v, w profiles at r/r1 = 0.5, 1, 1.5 for the default nu0,
  alpha, beta and for 0.1 and 0.01 times them, as the figure captions say).
* :func:`trajectory_figure` — a Fig. 4-1-style multi-panel time history of one case.
* :func:`sweep_figure` — report-style sensitivity plots from a sweep result.

Run ``python -m tmjax.plots wind -o figures`` or ``tmjax plot wind -o figures``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .units import FOOT, MPH  # noqa: E402
from .wind_field import Tornado, eddy_viscosity, stationary_wind  # noqa: E402

__all__ = ["wind_figures", "trajectory_figure", "sweep_figure"]


def _profiles(tornado, r_frac, z):
    w = np.asarray(stationary_wind(0.0, -r_frac * float(tornado.r1), z, tornado))
    # at (0, -r): azimuthal = +x, radial outward = -y
    return w[..., 0], -w[..., 1], w[..., 2]


def wind_figures(out_dir="figures", tornado: Tornado | None = None) -> list[Path]:
    """Write wind-field Figs 1-1, 1-2, 2-1, 2-2, 2-3 as PNG; return the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tornado = tornado or Tornado()
    paths = []
    z_ft = np.logspace(-2, np.log10(3000.0), 400)
    z = z_ft * FOOT

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.loglog(np.asarray(eddy_viscosity(z, tornado)) / FOOT**2, z_ft)
    ax.set_xlabel("eddy viscosity nu [ft^2/s]")
    ax.set_ylabel("height z [ft]")
    ax.set_title("Fig. 1-1: nu(z) = nu0 [z/((z+beta)(1-exp(-z/alpha)))]^2")
    ax.grid(True, which="both", alpha=0.3)
    paths.append(out / "fig_1-1_eddy_viscosity.png")
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 5))
    zz = np.linspace(0.0, 10.0, 400) * FOOT
    v, u, w = _profiles(tornado, 1.0, zz)
    ax.plot(v / MPH, zz / FOOT, label="v (swirl)")
    ax.plot(-u / MPH, zz / FOOT, label="-u (inflow)")
    ax.axvline(float(tornado.vmax) / 2 / MPH, color="k", lw=0.5, ls=":")
    ax.set_xlabel("speed [mph]")
    ax.set_ylabel("height [ft]")
    ax.set_title(f"Fig. 1-2: r = r1, V_max = {float(tornado.vmax) / MPH:.0f} mph, "
                 f"lat {float(tornado.latitude):.0f} deg\n(report: u = v = V/2 at z ~ 1.3 ft)")
    ax.legend()
    paths.append(out / "fig_1-2_near_ground_profiles.png")
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    for fig_no, factor in (("2-1", 1.0), ("2-2", 0.1), ("2-3", 0.01)):
        tor = Tornado(
            vmax=tornado.vmax, r1=tornado.r1, latitude=tornado.latitude,
            nu0=factor * tornado.nu0, alpha=factor * tornado.alpha, beta=factor * tornado.beta,
        )
        fig, axes = plt.subplots(1, 3, figsize=(12, 4.5), sharey=True)
        for ax, r_frac in zip(axes, (0.5, 1.0, 1.5), strict=True):
            v, u, w = _profiles(tor, r_frac, z)
            vm = float(tor.vmax)
            ax.semilogy(v / vm, z_ft, label="v/V_max")
            ax.semilogy(u / vm, z_ft, label="u/V_max")
            ax.semilogy(w / vm, z_ft, label="w/V_max")
            ax.set_title(f"r/r1 = {r_frac}")
            ax.set_xlabel("velocity / V_max")
            ax.grid(True, alpha=0.3)
        axes[0].set_ylabel("height [ft]")
        axes[0].legend()
        fig.suptitle(f"Fig. {fig_no}: {factor:g} x default (nu0, alpha, beta)")
        paths.append(out / f"fig_{fig_no}_profiles.png")
        fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
        plt.close(fig)
    return paths


def trajectory_figure(history, path, title="") -> Path:
    """Fig. 4-1-style panels from a :func:`tmjax.trajectory` DataFrame (English units)."""
    h = history
    t = h["t"]
    fig, axes = plt.subplots(3, 2, figsize=(11, 10), sharex=True)
    ax = axes[0, 0]
    for c in "xyz":
        ax.plot(t, h[c] / FOOT, label=c)
    ax.set_ylabel("position [ft]")
    ax.legend()
    ax = axes[0, 1]
    for c in "uvw":
        ax.plot(t, h[c] / FOOT, label=c)
    ax.plot(t, h["speed"] / FOOT, "k", label="speed")
    ax.set_ylabel("velocity [ft/s]")
    ax.legend()
    ax = axes[1, 0]
    for c in "xyz":
        ax.plot(t, h[f"wind_{c}"] / FOOT, label=f"wind {c}")
    ax.set_ylabel("wind [ft/s]")
    ax.legend()
    ax = axes[1, 1]
    if "yaw" in h:
        for c in ("yaw", "pitch", "roll"):
            ax.plot(t, h[c], label=c)
        ax.set_ylabel("Euler angles [deg]")
        ax.legend()
    ax = axes[2, 0]
    if "p" in h:
        for c in "pqr":
            ax.plot(t, h[c] / (2 * np.pi), label=f"omega_{c}")
        ax.set_ylabel("body rates [rev/s]")
        ax.legend()
    ax = axes[2, 1]
    if "CD" in h:
        ax.plot(t, h["CD"], label="C_D")
        ax.plot(t, h["CL"], label="C_L")
        ax.plot(t, h["Cm"], label="C_m")
        ax.set_ylabel("coefficients (model wind axes)")
        ax.legend()
    for a in axes[-1]:
        a.set_xlabel("time [s]")
    fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def sweep_figure(results, x: str, ys, path, *, reference=None, x_scale=1.0, x_unit="",
                 y_scale=1.0, y_unit="") -> Path:
    """Sensitivity plot: each of ``ys`` against ``x`` from a results DataFrame.

    ``reference``: optional dict y -> list of (x, y) report points (same display units).
    """
    ys = [ys] if isinstance(ys, str) else list(ys)
    fig, axes = plt.subplots(1, len(ys), figsize=(5 * len(ys), 4), squeeze=False)
    ok = results[results["status"] == "ok"].sort_values(x)
    for ax, y in zip(axes[0], ys, strict=True):
        ax.plot(ok[x] / x_scale, ok[y] / y_scale, "o-", label="tmjax")
        if reference and y in reference:
            pts = np.asarray(reference[y], float)
            ax.plot(pts[:, 0], pts[:, 1], "s", mfc="none", label="report")
        ax.set_xlabel(f"{x} [{x_unit}]" if x_unit else x)
        ax.set_ylabel(f"{y} [{y_unit}]" if y_unit else y)
        ax.grid(True, alpha=0.3)
        ax.legend()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


if __name__ == "__main__":  # pragma: no cover
    import sys

    from .cli import main

    sys.exit(main(["plot", *sys.argv[1:]]))
