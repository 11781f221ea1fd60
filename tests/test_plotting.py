"""Plots drawn by worker processes: the same files as in-process, a failed worker replaced, and
unused workers stopped."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.plotting import PlotWorkers, all_jobs, run_jobs

STATES = ["x_n", "y_n", "z_n", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
          "beta_1", "beta_2", "beta_3", "beta_4"]
INPUTS = ["omega_1", "omega_2", "omega_3", "omega_4", "beta_dot_1", "beta_dot_2", "beta_dot_3", "beta_dot_4"]


def jobs_for(out):  # type: ignore[no-untyped-def]
    t = np.linspace(0.0, 2.0, 201)
    x = np.vstack([np.sin((k + 1) * t) * (0.5 + 0.1 * k) for k in range(len(STATES))])
    x[2] = 1.0 - t  # depth: from 1 m below to 1 m above the surface
    u = np.vstack([300.0 + 100.0 * np.cos((k + 1) * t) for k in range(len(INPUTS))])
    jobs = all_jobs(t, x, u, STATES, INPUTS, out, z_surface=0.0, hull_height=0.1, tilt_limits=(-1.5, 1.5))
    jobs.append(("plot_crossing", {"t": t, "z_n": x[2], "submerged": np.clip(x[2] + 0.5, 0, 1),
                                   "rotor_in_water": (x[2][None, :] > np.array([[0.0], [0.02], [-0.02], [0.01]])) * 1.0,
                                   "path": out / "crossing.png", "z_surface": 0.0, "boundaries": [0.8, 1.1],
                                   "phase_names": ["a", "b", "c"]}))
    return jobs


def _pixels(path):  # type: ignore[no-untyped-def]
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGBA"))


def test_workers_draw_what_the_process_draws(tmp_path):
    local, remote = tmp_path / "local", tmp_path / "workers"
    files_local = run_jobs(jobs_for(local))
    with PlotWorkers(2) as workers:
        assert workers.n == 2
        workers.submit(jobs_for(remote))
        files_remote = workers.wait()
        assert len(workers.draw_cpu) == 2 and all(c > 0 for c in workers.draw_cpu)  # both drew
    names = sorted(f.name for f in files_local)
    assert names == sorted(f.name for f in files_remote) == sorted(
        ["states.png", "tilt_angles.png", "rotor_speeds.png", "depth.png", "side_view.png", "crossing.png"])
    for name in names:
        assert (remote / name).stat().st_size > 10_000
        np.testing.assert_array_equal(_pixels(local / name), _pixels(remote / name))


def test_a_failed_worker_is_replaced_in_process(tmp_path):
    with PlotWorkers(2) as workers:
        workers._procs[0].kill()
        workers._procs[0].wait()
        workers.submit(jobs_for(tmp_path))
        files = workers.wait()
    assert sorted(f.name for f in files) == sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(files) == 6 and all(f.stat().st_size > 10_000 for f in files)


def test_a_bad_job_raises_in_the_caller(tmp_path):
    with PlotWorkers(1) as workers:
        workers.submit([("plot_depth", {"t": np.arange(3.0), "z_n": np.arange(2.0), "path": tmp_path / "d.png"})])
        with pytest.raises(ValueError):  # the worker failed; drawn here, the error is the caller's
            workers.wait()


def test_unused_workers_are_stopped():
    workers = PlotWorkers(2)
    procs = list(workers._procs)
    workers.close()
    assert all(p.poll() is not None for p in procs)


def test_figures_made_ahead_draw_the_same_pixels(tmp_path):
    """A worker makes every plot's figure ahead and draws it once while it waits; a plot drawn on
    such a figure has the same pixels as one drawn on a new figure, and each figure serves once."""
    from tjff_ocp import plotting

    fresh, ahead = tmp_path / "fresh", tmp_path / "ahead"
    run_jobs(jobs_for(fresh))
    assert plotting.prepare_figures() == 6
    used = plotting._AHEAD_USED[0]
    files = run_jobs(jobs_for(ahead))
    assert plotting._AHEAD_USED[0] - used == 6 and not any(plotting._READY.values())  # all used, once
    assert len(files) == 6
    for f in files:
        np.testing.assert_array_equal(_pixels(fresh / f.name), _pixels(f))
    # a stop request before the first figure makes none
    assert plotting.prepare_figures(stop=lambda: True) == 0 and not any(plotting._READY.values())


def test_every_plot_is_written_when_wait_returns_even_from_a_slow_worker(tmp_path):
    """Jobs sent while the worker is still starting (it cuts its preparation short), with 40 x the
    samples (a slower drawing): when ``wait`` returns, all six files are written and complete, as
    the two drawers report them."""
    t = np.linspace(0.0, 2.0, 8001)
    x = np.vstack([np.sin((k + 1) * t) for k in range(len(STATES))])
    u = np.vstack([300.0 + 100.0 * np.cos((k + 1) * t) for k in range(len(INPUTS))])
    jobs = all_jobs(t, x, u, STATES, INPUTS, tmp_path, z_surface=0.0, hull_height=0.1, tilt_limits=(-1.5, 1.5))
    jobs.append(("plot_crossing", {"t": t, "z_n": x[2], "submerged": np.clip(x[2] + 0.5, 0, 1),
                                   "rotor_in_water": np.vstack([x[2] > 0] * 4) * 1.0, "path": tmp_path / "crossing.png",
                                   "boundaries": [0.8], "phase_names": ["a", "b"]}))
    with PlotWorkers(2) as workers:
        workers.submit(jobs)
        files = workers.wait()
        assert len(workers.draw_cpu) == 2 and len(workers.ahead) == 2 and sum(workers.ahead) <= 6
    assert sorted(f.name for f in files) == sorted(p.name for p in tmp_path.glob("*.png")) and len(files) == 6
    for f in files:
        assert f.stat().st_size > 10_000 and _pixels(f).shape[0] >= 400  # a whole PNG, readable
