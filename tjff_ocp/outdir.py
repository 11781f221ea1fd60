"""The output-folder guard: nothing the user wrote is replaced without ``--force``.

Every command that writes results checks its target before any work starts:

- ``--out`` naming an existing file (where a folder is expected), or a path below an existing file,
  is refused in one line;
- a folder that already holds a file of a name the command would write is refused unless
  ``--force`` is given (the message names the first such file);
- ``synth`` writes one data file and its ``.truth.json``: both are refused if they exist.

:data:`OUTPUT_NAMES` states once which files each command writes (checked by
``tests/cli/test_outdir.py`` against what the commands really write).
"""
from __future__ import annotations

from pathlib import Path

from tjff_ocp.errors import OutputExistsError

__all__ = ["OUTPUT_NAMES", "check_out_dir", "check_out_file", "existing_parent_file"]

_SIM_PLOTS = ("states.png", "tilt_angles.png", "rotor_speeds.png", "depth.png", "side_view.png")

#: The files each command writes into its ``--out`` folder.
OUTPUT_NAMES: dict[str, tuple[str, ...]] = {
    "simulate": ("simulation.csv", "summary.json") + _SIM_PLOTS,
    "solve": ("summary.json", "trajectory.csv", "solution.npz", "solver.log", "crossing.png") + _SIM_PLOTS,
    "linearize": ("lqr.json", "closed_loop.csv"),
    "identify": ("report.json", "report.md", "errors_before.csv", "errors_after.csv", "compare_heldout.png",
                 "ranking.png", "vehicle_augmented.yaml"),
    "evaluate": ("errors.csv", "errors.json"),
}


def existing_parent_file(path: Path) -> Path | None:
    """The first ancestor of ``path`` that exists and is not a folder, or None."""
    for parent in reversed(path.absolute().parents):
        if parent.exists() and not parent.is_dir():
            return parent
    return None


def check_out_dir(out: str | Path, names: tuple[str, ...] | list[str], force: bool = False,
                  option: str = "--out") -> Path:
    """Check an output folder before a run; returns it as a Path (not created here).

    Raises
    ------
    OutputExistsError
        if ``out`` is a file, lies below a file, or (without ``force``) holds one of ``names``.
    """
    out = Path(out)
    blocker = existing_parent_file(out)
    if blocker is not None:
        raise OutputExistsError(f"{out}: {option} lies below {blocker}, which is a file, not a folder")
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"{out}: {option} must be a folder; a file of that name exists (not replacing it)")
    if out.is_dir() and not force:
        existing = [n for n in names if (out / n).exists()]
        if existing:
            more = f" and {len(existing) - 1} more result file(s)" if len(existing) > 1 else ""
            raise OutputExistsError(f"{out / existing[0]}: exists{more}; refusing to replace results without "
                                    f"--force (or choose another {option})")
    return out


def check_out_file(path: str | Path, companions: tuple[str, ...] = (), force: bool = False,
                   option: str = "--out") -> Path:
    """Check an output file (and files named ``path`` + suffix in ``companions``) before a run.

    Raises
    ------
    OutputExistsError
        if ``path`` is a folder, lies below a file, or (without ``force``) it or a companion exists.
    """
    path = Path(path)
    blocker = existing_parent_file(path)
    if blocker is not None:
        raise OutputExistsError(f"{path}: {option} lies below {blocker}, which is a file, not a folder")
    if path.is_dir():
        raise OutputExistsError(f"{path}: {option} names a folder; expected a file name such as {path / 'data.csv'}")
    if not force:
        for p in (path, *(Path(str(path) + c) for c in companions)):
            if p.exists():
                raise OutputExistsError(f"{p}: exists; refusing to replace it without --force (or choose another "
                                        f"{option})")
    return path
