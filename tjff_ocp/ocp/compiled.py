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

* ``auto`` (default): use the compiled blocks found in the cache, never compile (a first run on a
  fresh machine is exactly as fast as without the cache);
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
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca

__all__ = ["mode", "cache_dir", "load_block", "compile_blocks", "CFLAGS"]

#: Compiler flags. ``-O1``: the Hessian blocks evaluate 1.9 x faster than at ``-O0`` for 3 x the
#: compile time (BENCHMARKS.md). No ``-ffast-math`` and no ``-march``: the generated code then does
#: the SX virtual machine's operations in its order, with its rounding.
CFLAGS = ("-O1", "-fPIC", "-shared")

#: names of a block's functions inside its library
_NAMES = ("blk", "jb", "gfb", "hb")

_NOTED: dict[str, bool] = {}


def mode() -> str:
    """``"auto"``, ``"compile"`` or ``"off"`` from ``TJFF_OCP_COMPILE`` (unknown values: ``"auto"``)."""
    v = os.environ.get("TJFF_OCP_COMPILE", "auto").strip().lower()
    if v in ("1", "yes", "on", "true", "compile"):
        return "compile"
    if v in ("0", "no", "off", "false"):
        return "off"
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


def load_block(key: str) -> tuple | None:
    """The compiled functions of the block with serialization hash ``key``, or ``None``.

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
    d = cache_dir()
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


def compile_blocks(items: list[tuple[str, ca.Function, tuple]]) -> dict[str, tuple]:
    """Compile blocks into the cache and load them.

    Parameters
    ----------
    items
        ``(key, fun, derivatives)`` per block: its serialization hash, the SX block function and
        its derivatives as :func:`tjff_ocp.ocp.blocks._block_derivatives` returns them.

    Returns
    -------
    dict
        key -> what :func:`load_block` returns, for the blocks that compiled (a block whose
        compiler run failed is left out: it stays on the SX virtual machine).
    """
    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _note(f"cannot create the compiled-code cache {d} ({exc.strerror}); using the SX virtual machine")
        return {}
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
                hit = load_block(key)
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
