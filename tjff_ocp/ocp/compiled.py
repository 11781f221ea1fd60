"""Compiled block functions: generated C for the NLP's small blocks, cached on disk (issue 14, item 4).

The engine evaluates the NLP from small per-block functions (:mod:`tjff_ocp.ocp.blocks`): one
collocation interval, one boundary condition, ... and, per block type, the nonzeros of its
constraint Jacobian, objective gradient and Lagrangian Hessian. CasADi's SX virtual machine
evaluates them; generated C evaluates the same operations in the same order (the same numbers to
the bit, ``tests/ocp/test_compiled.py``) 3-6 x faster. Compiling costs a C compiler run per block
type (about 10-20 s of CPU for the water exit's 32 block types at ``-O1``), so the compiled
libraries are kept on disk, one per block type, keyed by the SHA-1 of the block's CasADi
serialization: a later run of the same problem structure (any bounds, boundary values, durations or
mesh sizes) loads them in milliseconds and skips the symbolic derivation as well.

Switch (environment variable ``TJFF_OCP_COMPILE``):

* ``auto`` (default): use the compiled blocks found in the cache; ``tjff-ocp solve`` then hands the
  *hot* block types it did not find (those of at least :data:`HOT_INSTRUCTIONS` SX instructions with
  their derivatives: the collocation intervals and the hover conditions, nearly all of the
  evaluation work) to a detached background process once its result files are written, while its
  plots are drawn (:func:`compile_later`): the run's outputs never wait for a compiler, and a later
  run of the same problem structure loads the libraries. The background process runs at ``nice 19``, one at a time per user (a lock file in the
  temporary folder), and says nothing; without a C compiler nothing is started;
* ``cached``: use the compiled blocks found in the cache, never compile (not even in the
  background; the test suite's setting);
* ``1`` (or ``yes``, ``on``): also compile the blocks that are missing (with up to ``os.cpu_count()``
  compiler processes at once), then use them; the run that compiles is slower, every later one
  faster;
* ``0`` (or ``no``, ``off``): never use compiled code.

The cache lives in ``$TJFF_OCP_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/tjff-ocp`` (default
``~/.cache/tjff-ocp``), in a sub-folder named after the package version, the CasADi version, the
compiler command and the source of this module and of :mod:`tjff_ocp.ocp.blocks` (a change to any
of them starts a new folder). Files are written under a temporary name and renamed into place, so
concurrent runs never load a half-written library. The compiler is ``$CC`` (default ``gcc``); a
compiler that fails or is missing leaves the block on the SX virtual machine (a one-line note on
stderr, once per process).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca

__all__ = ["mode", "cache_dir", "load_block", "compile_blocks", "compile_later", "note_missing", "CFLAGS",
           "HOT_INSTRUCTIONS"]

#: Compiler flags. ``-O1``: the Hessian blocks evaluate 1.9 x faster than at ``-O0`` for 3 x the
#: compile time (BENCHMARKS.md). No ``-ffast-math`` and no ``-march``: the generated code then does
#: the SX virtual machine's operations in its order, with its rounding.
CFLAGS = ("-O1", "-fPIC", "-shared")

#: names of a block's functions inside its library
_NAMES = ("blk", "jb", "gfb", "hb")

_NOTED: dict[str, bool] = {}

#: a block type is *hot* (compiled in the background by :func:`compile_later`) if its function and
#: derivatives have at least this many SX instructions: on the water exit the three collocation
#: intervals (31 000 each) and the two hover conditions (8 300 and 7 700); every other block type
#: has fewer than 700 and costs more in compiler start-up than it saves
HOT_INSTRUCTIONS = 5000

#: the background compile's niceness (``os.nice``): it yields both cores to anything else the user runs
BACKGROUND_NICE = 19
#: At most this many background compile jobs wait or run at once per cache folder: a study that runs
#: ``tjff-ocp solve`` on many new structures does not queue one waiting process per run.
MAX_PENDING_JOBS = 2

#: key -> (SX block function, instructions): hot blocks this process looked up and did not find
_MISSING: "dict[str, tuple[ca.Function, int]]" = {}


def mode() -> str:
    """``"auto"``, ``"cached"``, ``"compile"`` or ``"off"`` from ``TJFF_OCP_COMPILE`` (unknown values:
    ``"auto"``)."""
    v = os.environ.get("TJFF_OCP_COMPILE", "auto").strip().lower()
    if v in ("1", "yes", "on", "true", "compile"):
        return "compile"
    if v in ("0", "no", "off", "false"):
        return "off"
    if v == "cached":
        return "cached"
    return "auto"


def _compiler() -> list[str]:
    return [os.environ.get("CC", "gcc"), *CFLAGS]


_DIR: dict[str, Path] = {}


def cache_dir() -> Path:
    """The cache folder of this package, CasADi and compiler version (created on first write)."""
    key = os.environ.get("TJFF_OCP_CACHE_DIR", "") + "|" + os.environ.get("XDG_CACHE_HOME", "")
    hit = _DIR.get(key)
    if hit is not None:
        return hit
    root = os.environ.get("TJFF_OCP_CACHE_DIR")
    if root:
        base = Path(root)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = Path(xdg) / "tjff-ocp"
    h = hashlib.sha1()
    here = Path(__file__).resolve().parent
    for src in (here / "compiled.py", here / "blocks.py"):
        h.update(src.read_bytes())
    h.update(" ".join(_compiler()).encode())
    h.update(ca.__version__.encode())
    d = base / f"blocks-{_package_version()}-casadi{ca.__version__}-{h.hexdigest()[:12]}"
    _DIR[key] = d
    return d


def _package_version() -> str:
    """The package's version from ``pyproject.toml`` next to the sources (editable installs), else
    from the installed metadata (slower to import, so second)."""
    pp = Path(__file__).resolve().parents[2] / "pyproject.toml"
    try:
        for line in pp.read_text().splitlines():
            if line.startswith("version"):
                return line.split("=", 1)[1].strip().strip('"')
    except OSError:
        pass
    try:
        from importlib.metadata import version

        return version("tjff-ocp")
    except Exception:  # noqa: BLE001 - neither: a version-less folder (the source hash still keys it)
        return "0"


def _note(msg: str) -> None:
    if not _NOTED.get(msg):
        _NOTED[msg] = True
        print(f"tjff-ocp: {msg}", file=sys.stderr, flush=True)


def load_block(key: str, folder: Path | None = None) -> tuple | None:
    """The compiled functions of the block with serialization hash ``key``, or ``None``.

    ``folder``: the cache folder (default :func:`cache_dir`).

    Returns
    -------
    tuple or None
        ``(fun, ((Jf, (r, c)), (Gf, (r, c)), (Hf, (r, c))))`` as
        :func:`tjff_ocp.ocp.blocks._block_derivatives` returns the derivatives, with
        ``ca.external`` functions; ``None`` if the cache has no complete entry (or compiled code is
        switched off).
    """
    if mode() == "off":
        return None
    d = cache_dir() if folder is None else Path(folder)
    so, meta = d / f"{key}.so", d / f"{key}.json"
    if not so.is_file() or not meta.is_file():
        return None
    try:
        info = json.loads(meta.read_text())
        fun = ca.external("blk", str(so))
        parts = []
        for name in _NAMES[1:]:
            rc = info.get(name)
            parts.append((None, None) if rc is None else (ca.external(name, str(so)), (rc[0], rc[1])))
    except (OSError, ValueError, RuntimeError) as exc:  # a damaged entry: ignore it (rebuilt by "compile")
        _note(f"compiled block {key[:12]} in {d} not usable ({type(exc).__name__}); using the SX virtual machine")
        return None
    return fun, tuple(parts)


def compile_blocks(items: list[tuple[str, ca.Function, tuple]], folder: Path | None = None,
                   quiet: bool = False) -> dict[str, tuple]:
    """Compile blocks into the cache and load them.

    Parameters
    ----------
    items
        ``(key, fun, derivatives)`` per block: its serialization hash, the SX block function and
        its derivatives as :func:`tjff_ocp.ocp.blocks._block_derivatives` returns them.
    folder
        The cache folder (default :func:`cache_dir`).
    quiet
        No line on stderr when compiling starts (the background process).

    Returns
    -------
    dict
        key -> what :func:`load_block` returns, for the blocks that compiled (a block whose
        compiler run failed is left out: it stays on the SX virtual machine).
    """
    d = cache_dir() if folder is None else Path(folder)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _note(f"cannot create the compiled-code cache {d} ({exc.strerror}); using the SX virtual machine")
        return {}
    if not quiet:
        print(f"tjff-ocp: compiling {len(items)} block function(s) into {d} (TJFF_OCP_COMPILE=1; later runs of "
              "this problem structure load them)", file=sys.stderr, flush=True)
    procs: list[tuple[str, subprocess.Popen, Path, dict]] = []
    tmpdir = Path(tempfile.mkdtemp(prefix="build-", dir=d))
    out: dict[str, tuple] = {}
    try:
        pending = []
        for key, fun, derivs in items:  # generate every source first: the largest compile first
            cname = f"b{key[:16]}.c"
            cg = ca.CodeGenerator(cname, {"with_header": False})
            cg.add(_renamed(fun, "blk"))
            info: dict[str, Any] = {}
            for name, (F, rc) in zip(_NAMES[1:], derivs):
                if F is not None:
                    cg.add(_renamed(F, name))
                    info[name] = [list(map(int, rc[0])), list(map(int, rc[1]))]
                else:
                    info[name] = None
            cg.generate(str(tmpdir) + os.sep)
            pending.append((key, tmpdir / cname, info))
        pending.sort(key=lambda it: -it[1].stat().st_size)
        n_par = max(1, os.cpu_count() or 1)
        while pending or procs:
            while pending and len(procs) < n_par:
                key, c_file, info = pending.pop(0)
                so_tmp = tmpdir / f"{key}.so"
                try:
                    with open(tmpdir / f"{key}.err", "wb") as err_fh:  # a file: a pipe could fill and block
                        p = subprocess.Popen([*_compiler(), "-o", str(so_tmp), str(c_file)],
                                             stdout=subprocess.DEVNULL, stderr=err_fh)
                except OSError as exc:
                    _note(f"no C compiler ({_compiler()[0]}: {exc.strerror}); using the SX virtual machine")
                    return out
                procs.append((key, p, so_tmp, info))
            done = [it for it in procs if it[1].poll() is not None]
            if not done:
                time.sleep(0.02)
                continue
            for it in done:
                procs.remove(it)
                key, p, so_tmp, info = it
                err = (tmpdir / f"{key}.err").read_bytes()
                if p.returncode != 0:
                    _note(f"the C compiler failed on block {key[:12]} "
                          f"({err.decode(errors='replace').strip()[:120]}); using the SX virtual machine")
                    continue
                meta_tmp = tmpdir / f"{key}.json"
                meta_tmp.write_text(json.dumps(info))
                os.replace(meta_tmp, d / f"{key}.json")  # metadata first: the library marks the entry
                os.replace(so_tmp, d / f"{key}.so")
                hit = load_block(key, d)
                if hit is not None:
                    out[key] = hit
    finally:
        for _, p, *_rest in procs:
            p.kill()
            p.wait()
        for f in tmpdir.iterdir():
            f.unlink(missing_ok=True)
        tmpdir.rmdir()
    return out


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """``f`` under another name (the library's symbol); SX functions keep their operations."""
    return ca.Function(name, f.sx_in(), f.call(f.sx_in()), f.name_in(), f.name_out())


def note_missing(key: str, fun: ca.Function, derivatives: tuple) -> None:
    """Remember a block the cache did not have, for :func:`compile_later` (hot blocks only)."""
    n = fun.n_instructions() + sum(F.n_instructions() for F, _ in derivatives if F is not None)
    if n >= HOT_INSTRUCTIONS:
        _MISSING[key] = (fun, n)


def _lock_path() -> Path:
    """The lock file that keeps background compiles one at a time for this user."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"tjff-ocp-compile-{uid}.lock"


#: A job file older than this (seconds) is left over from a background compile that died; it no
#: longer counts as pending.
STALE_JOB_S = 3600.0


def _pending_jobs(folder: Path) -> int:
    """Job files in ``folder`` that a live background compile may still be working on."""
    now = time.time()
    n = 0
    for job in folder.glob("job-*.json"):
        try:
            if now - job.stat().st_mtime < STALE_JOB_S:
                n += 1
        except OSError:
            continue
    return n


def _lower_priority(pid: int, nice: int) -> None:
    """Give process ``pid`` the niceness ``nice``, and its session's autogroup too (best effort).

    The background compile runs in a session of its own, and with the Linux scheduler's autogroups
    (``/proc/sys/kernel/sched_autogroup_enabled``) a process's niceness only ranks it within its
    session: the session itself would compete as an equal with the user's terminal, and a niced
    compile would still take a whole core from the next ``tjff-ocp solve`` (measured: 5.4 s instead
    of 3.6 s for the main job started while the compile ran). Done from the parent right after the
    start, so that the child's imports already run at low priority, and again by the child.
    """
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
    except (OSError, AttributeError):
        pass
    try:
        Path(f"/proc/{pid}/autogroup").write_text(f"{nice}\n")
    except OSError:
        pass


def compile_later() -> Path | None:
    """Start a detached, low-priority process that compiles the hot blocks this process did not find.

    Called by ``tjff-ocp solve`` once summary.json, trajectory.csv and solution.npz are written (while
    the plot workers draw), in the default mode ``auto`` only
    (``cached``, ``0`` and ``1`` start nothing). The blocks are serialized into a job file in the
    cache folder (``job-*.json``, removed by the background process when it is done); the process
    (``nice 19``, its own session, no terminal output) waits for any other background compile of
    this user to end, then compiles with :func:`compile_blocks` what is still missing. A later run
    of the same problem structure loads the libraries (:func:`load_block`).

    Returns
    -------
    Path or None
        The job file, or ``None`` if nothing was started (nothing missing, another mode, no C
        compiler, the cache folder not writable, :data:`MAX_PENDING_JOBS` jobs already waiting).
    """
    if mode() != "auto" or not _MISSING or not sys.executable:
        return None
    if shutil.which(_compiler()[0]) is None:
        return None
    d = cache_dir()
    if _pending_jobs(d) >= MAX_PENDING_JOBS:
        return None
    items = sorted(_MISSING.items(), key=lambda kv: -kv[1][1])
    job = {"folder": str(d), "nice": BACKGROUND_NICE, "lock": str(_lock_path()),
           "blocks": [{"key": k, "fun": f.serialize()} for k, (f, _) in items]}
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix="job-", suffix=".tmp", dir=d)
        with os.fdopen(fd, "w") as fh:
            json.dump(job, fh)
        path = Path(tmp).with_suffix(".json")
        os.replace(tmp, path)
        # the child imports this very package, also when it runs from a source tree that is not installed
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join([root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        proc = subprocess.Popen([sys.executable, "-c", "import sys; from tjff_ocp.ocp.compiled import background_main; "
                                 "background_main(sys.argv[1])", str(path)],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True, close_fds=True, cwd=str(d), env=env)
        _lower_priority(proc.pid, int(job["nice"]))
    except OSError:
        return None
    _MISSING.clear()
    return path


def background_main(job_file: str) -> None:
    """The background compile of :func:`compile_later` (run in its own process).

    Lowers its priority, waits for the user's compile lock, then compiles every block of the job
    that the cache does not hold in a usable state (a damaged entry is compiled again), writes
    ``last_compile.json`` (blocks compiled, CPU seconds of this process and its compilers, wall
    seconds after the lock) into the cache folder and removes the job file. A block whose
    serialization no longer hashes to its key is skipped.
    """
    path = Path(job_file)
    try:
        import fcntl
        import resource

        from tjff_ocp.ocp import blocks

        job = json.loads(path.read_text())
        _lower_priority(os.getpid(), int(job.get("nice", BACKGROUND_NICE)))
        with open(job.get("lock") or _lock_path(), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            t0 = time.perf_counter()
            d = Path(job["folder"])
            items = []
            for b in job["blocks"]:
                key = b["key"]
                if load_block(key, d) is not None:
                    continue
                fun = ca.Function.deserialize(b["fun"])
                if blocks._block_key(fun) != key:
                    continue
                items.append((key, fun, blocks._block_derivatives(fun, key)))
            built = compile_blocks(items, d, quiet=True) if items else {}
            ru = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
            (d / "last_compile.json").write_text(json.dumps({
                "blocks": len(items), "compiled": len(built), "wall_s": time.perf_counter() - t0,
                "cpu_s": sum(r.ru_utime + r.ru_stime for r in ru), "finished": time.time()}))
    finally:
        path.unlink(missing_ok=True)
