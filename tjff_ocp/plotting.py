"""Plots of time series: states, tilt angles, rotor speeds, depth with the water surface.

Uses matplotlib's non-interactive Agg backend; every function writes a PNG and returns its path.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_states", "plot_tilts", "plot_rotor_speeds", "plot_depth", "plot_side_view", "plot_all"]


def _draw_water(ax, z_surface: float, deepest: float) -> None:
    """Shade the water below the surface line (depth axis, down positive)."""
    ax.axhspan(z_surface, deepest, color="tab:blue", alpha=0.12, label="water")
    ax.axhline(z_surface, color="tab:blue", lw=1.2)


def _layout(fig, top: float = 0.92) -> None:
    """Fixed margins (room for tick and axis labels): ``tight_layout`` measured every text extent
    on an extra draw and took a third of the plotting time (benchmarks/bench_plots.py)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.75 / w, right=1 - 0.2 / w, bottom=0.5 / h, top=top, wspace=0.8 / w * 2.5,
                        hspace=0.12)


def _finish(fig, ax, path: str | Path) -> Path:
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    _layout(fig, 1 - 0.3 / fig.get_size_inches()[1])
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _series(names: Sequence[str], x: np.ndarray, name: str) -> np.ndarray:
    return x[list(names).index(name)]


def plot_states(t: np.ndarray, x: np.ndarray, state_names: Sequence[str], path: str | Path, title: str = "") -> Path:
    """Position (NED), attitude [deg], body velocities and rates against time."""
    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    groups = [("position [m] (NED)", ["x_n", "y_n", "z_n"], 1.0),
              ("attitude [deg]", ["phi", "theta", "psi"], np.rad2deg(1.0)),
              ("body velocity [m/s]", ["u", "v", "w"], 1.0),
              ("body rates [deg/s]", ["p", "q", "r"], np.rad2deg(1.0))]
    for ax, (label, names, scale) in zip(axs.flat, groups):
        for n in names:
            ax.plot(t, scale * _series(state_names, x, n), label=n)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title or "states")
    _layout(fig, 0.93)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_tilts(t: np.ndarray, x: np.ndarray, state_names: Sequence[str], path: str | Path,
               limits_rad: tuple[float, float] | None = None) -> Path:
    """Tilt angles beta_1..4 [deg] (0 = thrust up, +90 = horizontal tangential)."""
    fig, ax = plt.subplots(figsize=(9, 4))
    for i in range(1, 5):
        ax.plot(t, np.rad2deg(_series(state_names, x, f"beta_{i}")), label=f"beta_{i}")
    if limits_rad is not None:
        for lim in limits_rad:
            ax.axhline(np.rad2deg(lim), color="k", ls="--", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tilt angle [deg]")
    ax.set_title("tilt angles (0 deg = thrust up, 90 deg = tangential)")
    ax.grid(alpha=0.3)
    ax.legend()
    _layout(fig, 0.9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_rotor_speeds(t: np.ndarray, omega: np.ndarray, path: str | Path) -> Path:
    """Rotor (propeller) speeds [rad/s], shape (4, N)."""
    fig, ax = plt.subplots(figsize=(9, 4))
    for i in range(4):
        ax.step(t, omega[i], where="post", label=f"omega_{i+1}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rotor speed [rad/s]")
    ax.set_yscale("symlog", linthresh=10.0)
    ax.grid(alpha=0.3)
    ax.legend()
    _layout(fig, 0.95)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_depth(t: np.ndarray, z_n: np.ndarray, path: str | Path, z_surface: float = 0.0,
               hull_height: float | None = None) -> Path:
    """Depth z_n [m] (down positive, axis inverted so up is up) with the water surface drawn."""
    fig, ax = plt.subplots(figsize=(9, 4))
    lo = min(z_n.min(), z_surface) - 0.2
    hi = max(z_n.max(), z_surface) + 0.2
    _draw_water(ax, z_surface, hi)
    if hull_height:
        ax.axhspan(z_surface - hull_height / 2, z_surface + hull_height / 2, color="tab:cyan", alpha=0.15,
                   label="crossing band")
    ax.plot(t, z_n, color="k", label="z_n (body origin)")
    ax.set_ylim(hi, lo)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("depth z_n [m] (down +)")
    return _finish(fig, ax, path)


def plot_side_view(x_n: np.ndarray, z_n: np.ndarray, path: str | Path, z_surface: float = 0.0) -> Path:
    """Side view of the path (x_n against depth, up is up) with the water surface."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    lo = min(z_n.min(), z_surface) - 0.3
    hi = max(z_n.max(), z_surface) + 0.3
    _draw_water(ax, z_surface, hi)
    ax.plot(x_n, z_n, "k-", lw=1.5, label="path")
    ax.plot(x_n[0], z_n[0], "go", label="start")
    ax.plot(x_n[-1], z_n[-1], "rs", label="end")
    ax.set_ylim(hi, lo)
    ax.set_xlabel("x_n [m] (north)")
    ax.set_ylabel("depth z_n [m]")
    return _finish(fig, ax, path)


def plot_all(t: np.ndarray, x: np.ndarray, u: np.ndarray, state_names: Sequence[str], input_names: Sequence[str],
             out_dir: str | Path, z_surface: float = 0.0, hull_height: float | None = None,
             tilt_limits: tuple[float, float] | None = None) -> list[Path]:
    """Write states.png, tilt_angles.png, rotor_speeds.png, depth.png and side_view.png to ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    omega_rows = [list(input_names).index(f"omega_{i}") for i in range(1, 5)]
    z = _series(state_names, x, "z_n")
    return [
        plot_states(t, x, state_names, out / "states.png"),
        plot_tilts(t, x, state_names, out / "tilt_angles.png", tilt_limits),
        plot_rotor_speeds(t, u[omega_rows], out / "rotor_speeds.png"),
        plot_depth(t, z, out / "depth.png", z_surface, hull_height),
        plot_side_view(_series(state_names, x, "x_n"), z, out / "side_view.png", z_surface),
    ]
