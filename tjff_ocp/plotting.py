"""Plots of time series: states, tilt angles, rotor speeds, depth with the water surface, and the
surface crossing of a maneuver.

Uses matplotlib's non-interactive Agg backend; every function writes a PNG and returns its path.
matplotlib is imported when the first plot is drawn, not with this module.

Drawing costs about a second of CPU for the six plots of a maneuver and importing matplotlib half
a second more. :class:`PlotWorkers` moves both off a command's critical path: a worker process
starts (and imports matplotlib) while the command computes, then forks into as many drawers as
asked and they draw their shares of the plots in parallel when the data is ready; the command waits
for them, so the files exist when it returns.

Run ``python3 -m tjff_ocp.plotting --worker`` only through :class:`PlotWorkers` (it reads its
jobs from stdin).
"""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["plot_states", "plot_tilts", "plot_rotor_speeds", "plot_depth", "plot_side_view", "plot_all",
           "plot_crossing", "all_jobs", "run_jobs", "PlotWorkers", "prepare_figures"]

#: PNG resolution and zlib level: level 1 encodes in ~half the time of the default 6 for files
#: ~1.3 x larger (benchmarks/bench_plots.py); the pixels are the same.
DPI = 100
_PNG = {"compress_level": 1}

_PLT: Any = None


def _pyplot():  # type: ignore[no-untyped-def]
    """matplotlib.pyplot on the Agg backend, imported on first use."""
    global _PLT
    if _PLT is None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        _PLT = plt
    return _PLT


#: At most this many intervals between major ticks on a linear axis (matplotlib's automatic choice
#: puts up to 9-10 on a wide axis; every tick is a label, a tick line and a grid line to draw: 5
#: cut the drawing of the states plot by a fifth).
MAX_TICKS = 5


def _save(fig, path: str | Path) -> Path:
    fig.savefig(path, dpi=DPI, pil_kwargs=_PNG)
    _pyplot().close(fig)
    return Path(path)


#: Figures made ahead, per plot function: a plot worker makes every plot's skeleton (figure, axes,
#: fixed labels, grid, margins, tick locators) and draws it once while it waits for its jobs, so
#: that drawing a plot is only its data, legend and the final draw (the tick artists, the text
#: layouts and the axes exist: the six plots of the water exit in 0.5 instead of 0.8 s of CPU,
#: the same pixels; BENCHMARKS.md, "Main job, round 5").
_READY: dict[str, list[tuple[Any, Any]]] = {}


def _new_skeleton(kind: str) -> tuple[Any, Any]:
    """A new skeleton of plot ``kind`` with its tick locators set."""
    from matplotlib.ticker import MaxNLocator

    fig, axs = _SKELETONS[kind]()
    for ax in fig.axes:
        for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
            if scale == "linear":
                axis.set_major_locator(MaxNLocator(nbins=MAX_TICKS, steps=[1, 2, 2.5, 5, 10]))
    return fig, axs


_AHEAD_USED = [0]  # figures made ahead that plots were drawn on, in this process


def _figure(kind: str) -> tuple[Any, Any]:
    """The figure and axes to draw plot ``kind`` on: one made ahead (:data:`_READY`), else a new one."""
    ready = _READY.get(kind)
    if ready:
        _AHEAD_USED[0] += 1
        return ready.pop()
    return _new_skeleton(kind)


def prepare_figures(stop=None) -> int:  # type: ignore[no-untyped-def]
    """Make every plot's skeleton and draw it once (in memory), for the plots drawn later in this
    process (:data:`_READY`; a plot worker calls it while it waits), the costliest first.

    ``stop``: called before each skeleton; if it returns true, the rest are not made (the jobs
    have come: they then draw on new figures, as in-process). Returns the number made.
    """
    made = 0
    for kind in _SKELETONS:
        if stop is not None and stop():
            break
        fig, axs = _new_skeleton(kind)
        fig.canvas.draw()
        _READY.setdefault(kind, []).append((fig, axs))
        made += 1
    return made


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


def _frame(fig, ax) -> None:
    """Grid and margins of the one-axes plots (their skeleton)."""
    ax.grid(alpha=0.3)
    _layout(fig, 1 - 0.3 / fig.get_size_inches()[1])


def _finish(fig, ax, path: str | Path) -> Path:
    ax.legend(loc="best")
    return _save(fig, path)


def _series(names: Sequence[str], x: np.ndarray, name: str) -> np.ndarray:
    return x[list(names).index(name)]


_STATE_GROUPS = [("position [m] (NED)", ["x_n", "y_n", "z_n"], 1.0),
                 ("attitude [deg]", ["phi", "theta", "psi"], float(np.rad2deg(1.0))),
                 ("body velocity [m/s]", ["u", "v", "w"], 1.0),
                 ("body rates [deg/s]", ["p", "q", "r"], float(np.rad2deg(1.0)))]


def _skeleton_states():  # type: ignore[no-untyped-def]
    fig, axs = _pyplot().subplots(2, 2, figsize=(11, 7), sharex=True)
    for ax, (label, _, _) in zip(axs.flat, _STATE_GROUPS):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axs[-1]:
        ax.set_xlabel("time [s]")
    _layout(fig, 0.93)
    return fig, axs


def plot_states(t: np.ndarray, x: np.ndarray, state_names: Sequence[str], path: str | Path, title: str = "") -> Path:
    """Position (NED), attitude [deg], body velocities and rates against time."""
    fig, axs = _figure("plot_states")
    for ax, (_, names, scale) in zip(axs.flat, _STATE_GROUPS):
        for n in names:
            ax.plot(t, scale * _series(state_names, x, n), label=n)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(title or "states")
    return _save(fig, path)


def plot_tilts(t: np.ndarray, x: np.ndarray, state_names: Sequence[str], path: str | Path,
               limits_rad: tuple[float, float] | None = None) -> Path:
    """Tilt angles beta_1..4 [deg] (0 = thrust up, +90 = horizontal tangential)."""
    fig, ax = _figure("plot_tilts")
    for i in range(1, 5):
        ax.plot(t, np.rad2deg(_series(state_names, x, f"beta_{i}")), label=f"beta_{i}")
    if limits_rad is not None:
        for lim in limits_rad:
            ax.axhline(np.rad2deg(lim), color="k", ls="--", lw=0.8)
    ax.legend()
    return _save(fig, path)


def _skeleton_tilts():  # type: ignore[no-untyped-def]
    fig, ax = _pyplot().subplots(figsize=(9, 4))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tilt angle [deg]")
    ax.set_title("tilt angles (0 deg = thrust up, 90 deg = tangential)")
    ax.grid(alpha=0.3)
    _layout(fig, 0.9)
    return fig, ax


def plot_rotor_speeds(t: np.ndarray, omega: np.ndarray, path: str | Path) -> Path:
    """Rotor (propeller) speeds [rad/s], shape (4, N)."""
    fig, ax = _figure("plot_rotor_speeds")
    for i in range(4):
        ax.step(t, omega[i], where="post", label=f"omega_{i+1}")
    ax.legend()
    return _save(fig, path)


def _skeleton_rotor_speeds():  # type: ignore[no-untyped-def]
    fig, ax = _pyplot().subplots(figsize=(9, 4))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rotor speed [rad/s]")
    ax.set_yscale("symlog", linthresh=10.0)
    ax.grid(alpha=0.3)
    _layout(fig, 0.95)
    return fig, ax


def plot_depth(t: np.ndarray, z_n: np.ndarray, path: str | Path, z_surface: float = 0.0,
               hull_height: float | None = None) -> Path:
    """Depth z_n [m] (down positive, axis inverted so up is up) with the water surface drawn."""
    fig, ax = _figure("plot_depth")
    lo = min(z_n.min(), z_surface) - 0.2
    hi = max(z_n.max(), z_surface) + 0.2
    _draw_water(ax, z_surface, hi)
    if hull_height:
        ax.axhspan(z_surface - hull_height / 2, z_surface + hull_height / 2, color="tab:cyan", alpha=0.15,
                   label="crossing band")
    ax.plot(t, z_n, color="k", label="z_n (body origin)")
    ax.set_ylim(hi, lo)
    return _finish(fig, ax, path)


def _skeleton_depth():  # type: ignore[no-untyped-def]
    fig, ax = _pyplot().subplots(figsize=(9, 4))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("depth z_n [m] (down +)")
    _frame(fig, ax)
    return fig, ax


def plot_side_view(x_n: np.ndarray, z_n: np.ndarray, path: str | Path, z_surface: float = 0.0) -> Path:
    """Side view of the path (x_n against depth, up is up) with the water surface."""
    fig, ax = _figure("plot_side_view")
    lo = min(z_n.min(), z_surface) - 0.3
    hi = max(z_n.max(), z_surface) + 0.3
    _draw_water(ax, z_surface, hi)
    ax.plot(x_n, z_n, "k-", lw=1.5, label="path")
    ax.plot(x_n[0], z_n[0], "go", label="start")
    ax.plot(x_n[-1], z_n[-1], "rs", label="end")
    ax.set_ylim(hi, lo)
    return _finish(fig, ax, path)


def _skeleton_side_view():  # type: ignore[no-untyped-def]
    fig, ax = _pyplot().subplots(figsize=(9, 4.5))
    ax.set_xlabel("x_n [m] (north)")
    ax.set_ylabel("depth z_n [m]")
    _frame(fig, ax)
    return fig, ax


def plot_crossing(t: np.ndarray, z_n: np.ndarray, submerged: np.ndarray, rotor_in_water: np.ndarray,
                  path: str | Path, z_surface: float = 0.0, boundaries: Sequence[float] = (),
                  phase_names: Sequence[str] = ()) -> Path:
    """Depth, the hull's submerged fraction and each rotor's medium against time, with the phase
    boundaries (dotted). ``rotor_in_water`` is (n_rotors, N), 1 in water and 0 in air."""
    fig, axs = _figure("plot_crossing")
    axs[0].axhspan(z_surface, max(z_n.max(), 0) + 0.1, color="tab:blue", alpha=0.12, label="water")
    axs[0].axhline(z_surface, color="tab:blue")
    axs[0].plot(t, z_n, "k", label="z_n (body origin)")
    axs[0].set_ylim(max(z_n.max(), 0) + 0.1, min(z_n.min(), 0) - 0.1)
    axs[1].plot(t, submerged, "k", label="hull submerged fraction")
    for i in range(rotor_in_water.shape[0]):
        axs[1].plot(t, rotor_in_water[i], "--", lw=1, label=f"rotor {i + 1} in water")
    for ax in axs:
        for tb in boundaries:
            ax.axvline(tb, color="tab:red", lw=0.8, ls=":")
        ax.legend(loc="best", fontsize=8)
    axs[0].set_title("surface crossing (dotted: phase boundaries " + " | ".join(phase_names) + ")")
    return _save(fig, path)


def _skeleton_crossing():  # type: ignore[no-untyped-def]
    fig, axs = _pyplot().subplots(2, 1, figsize=(9, 6), sharex=True)
    axs[0].set_ylabel("depth z_n [m] (down +)")
    axs[1].set_ylabel("fraction [-]")
    axs[1].set_xlabel("time [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.09, top=0.94, hspace=0.12)  # fixed: no tight_layout pass
    return fig, axs


#: Drawing cost of each plot of the water exit [CPU s, in a worker, on the figures made ahead], to
#: share them between workers (the busier of two draws 0.29 s of the 0.54 s)
_COST = {"plot_states": 0.163, "plot_crossing": 0.127, "plot_tilts": 0.069, "plot_rotor_speeds": 0.071,
         "plot_depth": 0.059, "plot_side_view": 0.054}


def all_jobs(t: np.ndarray, x: np.ndarray, u: np.ndarray, state_names: Sequence[str], input_names: Sequence[str],
             out_dir: str | Path, z_surface: float = 0.0, hull_height: float | None = None,
             tilt_limits: tuple[float, float] | None = None) -> list[tuple[str, dict[str, Any]]]:
    """The plots of :func:`plot_all` as ``(function name, keyword arguments)`` jobs (for
    :func:`run_jobs` or :class:`PlotWorkers`)."""
    out = Path(out_dir)
    omega_rows = [list(input_names).index(f"omega_{i}") for i in range(1, 5)]
    z = _series(state_names, x, "z_n")
    names = list(state_names)
    return [
        ("plot_states", {"t": t, "x": x, "state_names": names, "path": out / "states.png"}),
        ("plot_tilts", {"t": t, "x": x, "state_names": names, "path": out / "tilt_angles.png",
                        "limits_rad": tilt_limits}),
        ("plot_rotor_speeds", {"t": t, "omega": u[omega_rows], "path": out / "rotor_speeds.png"}),
        ("plot_depth", {"t": t, "z_n": z, "path": out / "depth.png", "z_surface": z_surface,
                        "hull_height": hull_height}),
        ("plot_side_view", {"x_n": _series(state_names, x, "x_n"), "z_n": z, "path": out / "side_view.png",
                            "z_surface": z_surface}),
    ]


_JOB_FUNCTIONS = ("plot_states", "plot_tilts", "plot_rotor_speeds", "plot_depth", "plot_side_view", "plot_crossing")
#: the skeleton of each plot function's figure (:func:`_figure`), the costliest plot first
_SKELETONS = {"plot_states": _skeleton_states, "plot_crossing": _skeleton_crossing,
              "plot_rotor_speeds": _skeleton_rotor_speeds, "plot_tilts": _skeleton_tilts, "plot_depth": _skeleton_depth,
              "plot_side_view": _skeleton_side_view}


def run_jobs(jobs: Sequence[tuple[str, dict[str, Any]]]) -> list[Path]:
    """Draw ``(function name, keyword arguments)`` jobs in this process; returns the files."""
    out = []
    for name, kwargs in jobs:
        if name not in _JOB_FUNCTIONS:
            raise ValueError(f"unknown plot {name!r}; expected one of {', '.join(_JOB_FUNCTIONS)}")
        Path(kwargs["path"]).parent.mkdir(parents=True, exist_ok=True)
        out.append(globals()[name](**kwargs))
    return out


def plot_all(t: np.ndarray, x: np.ndarray, u: np.ndarray, state_names: Sequence[str], input_names: Sequence[str],
             out_dir: str | Path, z_surface: float = 0.0, hull_height: float | None = None,
             tilt_limits: tuple[float, float] | None = None) -> list[Path]:
    """Write states.png, tilt_angles.png, rotor_speeds.png, depth.png and side_view.png to ``out_dir``."""
    return run_jobs(all_jobs(t, x, u, state_names, input_names, out_dir, z_surface, hull_height, tilt_limits))


class PlotWorkers:
    """Worker processes that import matplotlib now and draw plots later, in parallel.

    Start them as early as possible (the import then overlaps the command's own work on a second
    core); :meth:`submit` hands them the jobs (shared by cost), :meth:`wait` waits until every file
    is written. One process imports matplotlib and warms up; when the jobs come it forks the other
    drawers, which inherit the import (on 2 cores, ``n`` separate imports competed with the
    command's own work: BENCHMARKS.md, "main job, round 4"). A worker that could not start or failed
    is replaced by drawing the jobs in this process, so the plots are written either way (an error
    in a plot raises as it would in-process).

    Parameters
    ----------
    n
        Number of drawers (0: draw in this process).
    """

    def __init__(self, n: int = 2):
        self._procs: list[subprocess.Popen] = []
        self._jobs: list[list[tuple[str, dict[str, Any]]]] = []
        self.wait_time = 0.0  #: wall seconds :meth:`wait` waited for the workers
        self.draw_cpu: list[float] = []  #: CPU seconds each worker spent drawing (benchmarks)
        self.ahead: list[int] = []  #: per drawer, the plots drawn on figures made ahead (:func:`prepare_figures`)
        self.overlap_cpu = 0.0  #: CPU seconds this process worked between :meth:`submit` and :meth:`wait`
        self._submit_cpu = 0.0
        self._drawers = 0
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
                   MPLBACKEND="Agg")
        # the workers import this same package (not one that happens to be in their working folder)
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        # one process imports matplotlib and warms up; it forks the other drawers when the jobs come
        # (one import on the second core instead of n: the n imports competed with this process)
        if int(n) > 0:
            try:
                self._procs.append(subprocess.Popen(
                    [sys.executable, "-m", "tjff_ocp.plotting", "--worker", str(int(n))], stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env))
                self._drawers = int(n)
            except OSError:
                pass

    @property
    def n(self) -> int:
        """Number of drawing workers (0 if none could start)."""
        return self._drawers if self._procs else 0

    def submit(self, jobs: Sequence[tuple[str, dict[str, Any]]]) -> None:
        """Share ``jobs`` between the workers (largest first, to the least loaded) and send them."""
        buckets: list[list[tuple[str, dict[str, Any]]]] = [[] for _ in range(max(self.n, 1))]
        load = [0.0] * len(buckets)
        for job in sorted(jobs, key=lambda j: -_COST.get(j[0], 1.0)):
            k = int(np.argmin(load))
            buckets[k].append(job)
            load[k] += _COST.get(job[0], 1.0)
        self._jobs = buckets
        self._submit_cpu = time.process_time()
        for proc in self._procs:
            try:
                pickle.dump(buckets, proc.stdin)  # type: ignore[arg-type]
                proc.stdin.close()  # type: ignore[union-attr]
            except (OSError, ValueError):  # the worker died: wait() draws its jobs here
                pass

    def wait(self) -> list[Path]:
        """Wait for the workers; returns the files written (drawing here what a worker did not)."""
        t0 = time.perf_counter()
        self.overlap_cpu = time.process_time() - self._submit_cpu
        files: list[Path] = []
        if not self._procs:
            files = run_jobs([j for b in self._jobs for j in b])
        for proc in self._procs:
            out = proc.stdout.read()  # type: ignore[union-attr]
            proc.stdout.close()  # type: ignore[union-attr]
            if proc.wait() == 0:
                for ln in out.decode().splitlines():
                    if ln.startswith("#cpu "):
                        self.draw_cpu.append(float(ln.split()[1]))
                    elif ln.startswith("#ahead "):
                        self.ahead.append(int(ln.split()[1]))
                    elif ln.strip():
                        files.append(Path(ln))
            else:
                files += run_jobs([j for b in self._jobs for j in b])  # raises here what the worker hit
        self._procs, self._jobs = [], []
        self.wait_time = time.perf_counter() - t0
        return files

    def close(self) -> None:
        """Stop the workers that are still running (no jobs, or an error before :meth:`wait`)."""
        for proc in self._procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            for pipe in (proc.stdin, proc.stdout):
                if pipe is not None and not pipe.closed:
                    pipe.close()
        self._procs, self._jobs = [], []

    def __enter__(self) -> "PlotWorkers":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _warm_up(stop=None) -> None:  # type: ignore[no-untyped-def]
    """Draw a small figure with text and a legend into a PNG in memory (loads the fonts, the glyph
    cache and the PNG writer), then make and draw every plot's skeleton (:func:`prepare_figures`;
    ``stop`` as there), before the real plots are asked for."""
    import io

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0.0, 1.0], [0.0, 1.0], label="warm-up 0123456789")
    ax.set_xlabel("time [s]")
    ax.legend(loc="best", fontsize=8)
    fig.savefig(io.BytesIO(), format="png", dpi=DPI, pil_kwargs=_PNG)
    plt.close(fig)
    prepare_figures(stop)


def _draw(bucket: list[tuple[str, dict[str, Any]]]) -> str:
    """Draw ``bucket``; the worker's report: one file per line, then ``#cpu SECONDS`` and ``#ahead N``
    (the plots drawn on figures made ahead)."""
    c0 = time.process_time()
    a0 = _AHEAD_USED[0]
    files = run_jobs(bucket)
    return "".join(f"{f}\n" for f in files) + f"#cpu {time.process_time() - c0:.4f}\n#ahead {_AHEAD_USED[0] - a0}\n"


def _worker_main(n: int = 1) -> int:
    """The worker: import matplotlib, warm up, read the pickled job buckets (one per drawer) from
    stdin, fork a drawer per bucket after the first (which it draws itself; without ``os.fork``
    it draws them all), print the files. Exits quietly when its input ends without jobs; exit 1
    if any drawer failed (the caller then draws every plot itself)."""
    import select

    def jobs_waiting() -> bool:  # the jobs (or the end of the input) have come: stop preparing
        try:
            return bool(select.select([sys.stdin.buffer], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    _warm_up(jobs_waiting)
    data = sys.stdin.buffer.read()
    if not data:
        return 0
    buckets = [b for b in pickle.loads(data) if b]
    children: list[tuple[int, int]] = []
    report = ""
    for bucket in buckets[1:]:
        if not hasattr(os, "fork"):
            report += _draw(bucket)
            continue
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the drawer: draw, report through the pipe, leave without any clean-up
            os.close(r)
            code = 1
            try:
                with os.fdopen(w, "w") as fh:
                    fh.write(_draw(bucket))
                code = 0
            finally:
                os._exit(code)
        os.close(w)
        children.append((pid, r))
    ok = True
    if buckets:
        report = _draw(buckets[0]) + report
    for pid, r in children:
        with os.fdopen(r) as fh:
            report += fh.read()
        ok = os.waitpid(pid, 0)[1] == 0 and ok
    if not ok:
        return 1
    sys.stdout.write(report)
    return 0


if __name__ == "__main__" and sys.argv[1:2] == ["--worker"]:
    sys.exit(_worker_main(int(sys.argv[2]) if len(sys.argv) > 2 else 1))
