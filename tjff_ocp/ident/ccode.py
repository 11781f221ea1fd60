"""Compiled shooting intervals of the output-error fits (issue 12, item 5).

The Gauss-Newton fits of :mod:`tjff_ocp.ident.fit` spend most of their time evaluating one
shooting interval (a few samples of RK3 substeps) with its forward derivative, mapped over a few
hundred intervals per iteration. CasADi's SX virtual machine runs those ~175 000 instructions per
interval at about 6 ns each. Here the interval is written as a small CasADi MX graph that calls the
model's stage function (f with its sparse Jacobians, the non-free parameters folded in as numbers)
once per RK stage, and that graph is generated as C and compiled with ``gcc -Og``: about 1 s of
compiler CPU per discrete model, after which one interval costs about a fifth of the virtual
machine's time. A fit evaluates its intervals 20-60 times, so the compile pays back within the fit
that triggers it. The compiled code does the virtual machine's operations in the same order (the
same numbers, ``tests/ident/test_fit.py``).

Libraries are kept on disk, keyed by the SHA-1 of the generated C source (so a later fit or run of
the same model structure, free set and fixed parameter values loads them in milliseconds), in
``$TJFF_OCP_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/tjff-ocp`` (``~/.cache/tjff-ocp``), in a
sub-folder per CasADi version and compiler command. Files are written under a temporary name and
renamed into place, so concurrent processes (the forked fit workers) never load a half-written one.

Switch: ``TJFF_IDENT_COMPILE=0`` (or ``no``, ``off``) keeps every interval on the SX virtual machine;
the default compiles (``verbose``: and says so on stderr for every library compiled). The compiler is ``$CC`` (default ``gcc``); a compiler that is missing or fails
leaves the intervals on the virtual machine (a one-line note on stderr, once per process).
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

__all__ = ["enabled", "compile_functions", "compile_start", "PendingCompile", "CFLAGS"]

#: Compiler flags: no ``-ffast-math`` and no ``-march``, so the generated code rounds as the virtual
#: machine does. ``-Og``: the exact interval evaluates as fast as at ``-O1`` (0.094 s against 0.096 s for 500
#: intervals; ``-O0`` 0.30 s, the virtual machine 0.59 s) for three quarters of its compile time.
CFLAGS = ("-Og", "-fPIC", "-shared")

_NOTED: dict[str, bool] = {}
_FAILED = [False]
_LOADED: dict[str, dict] = {}


def enabled() -> bool:
    """False when ``TJFF_IDENT_COMPILE`` is ``0``/``no``/``off``/``false`` or a compiler run failed in
    this process."""
    v = os.environ.get("TJFF_IDENT_COMPILE", "1").strip().lower()
    return v not in ("0", "no", "off", "false") and not _FAILED[0]


def _note(msg: str) -> None:
    if not _NOTED.get(msg):
        _NOTED[msg] = True
        print(f"tjff-ocp: {msg}", file=sys.stderr, flush=True)


def _compiler() -> list[str]:
    return [os.environ.get("CC", "gcc"), *CFLAGS]


def cache_dir() -> Path:
    """The folder of the compiled intervals of this CasADi version and compiler command."""
    root = os.environ.get("TJFF_OCP_CACHE_DIR")
    if root:
        base = Path(root)
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")) / "tjff-ocp"
    h = hashlib.sha1(" ".join(_compiler()).encode()).hexdigest()[:10]
    return base / f"ident-casadi{ca.__version__}-{h}"


def compile_functions(funcs: dict[str, ca.Function]) -> dict[str, ca.Function] | None:
    """``funcs`` (name -> CasADi function) generated as C in one library, compiled (or found in the
    cache) and loaded: name -> ``ca.external`` with the same inputs and outputs. ``None`` when
    compiling is switched off, no compiler runs, or it fails (the caller keeps the originals)."""
    return compile_start(funcs).result()


class PendingCompile:
    """A library being compiled in the background (:func:`compile_start`): the compiler runs as its own
    process while the caller goes on; :meth:`result` waits for it and loads the library (what
    :func:`compile_functions` returns)."""

    def __init__(self, funcs: dict[str, ca.Function]):
        self.funcs = funcs
        self._done: dict[str, ca.Function] | None = None
        self._finished = False
        self._proc: subprocess.Popen | None = None
        self._so: Path | None = None
        if not enabled():
            self._finished = True
            return
        cg = ca.CodeGenerator("ident_int.c", {"with_header": False})
        for name, f in funcs.items():
            cg.add(f if f.name() == name else _renamed(f, name))
        src = cg.dump()
        self._key = key = hashlib.sha1(src.encode()).hexdigest()
        if key in _LOADED:
            self._done, self._finished = _LOADED[key], True
            return
        self._dir = d = cache_dir()
        self._so = so = d / f"{key}.so"
        if so.is_file() or _wait_for_other(d, key):
            return
        try:
            d.mkdir(parents=True, exist_ok=True)
            fd, self._c_tmp = tempfile.mkstemp(suffix=".c", prefix="build-", dir=d)
            with os.fdopen(fd, "w") as fh:
                fh.write(src)
            self._so_tmp = self._c_tmp[:-2] + ".so"
            self._t0, self._kb = time.time(), len(src) // 1000
            self._proc = subprocess.Popen([*_compiler(), "-o", self._so_tmp, self._c_tmp], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.PIPE)
        except OSError as exc:
            self._cleanup()
            self._fail_os(exc)

    def _fail_os(self, exc: OSError) -> None:
        _FAILED[0] = True
        _note(f"no compiled shooting intervals ({_compiler()[0]}: {exc.strerror or exc}); the fits use the SX "
              "virtual machine")
        self._finished = True

    def _cleanup(self) -> None:
        for f in (getattr(self, "_c_tmp", None), getattr(self, "_so_tmp", None),
                  str(self._dir / f"{self._key}.lock") if self._so is not None else None):
            if f and os.path.exists(f):
                os.unlink(f)

    def __del__(self) -> None:
        # dropped without result() (the caller failed meanwhile): finish anyway, so that the library is renamed
        # into place and the claim removed; a later process would otherwise wait for a stale claim
        if not getattr(self, "_finished", True) and getattr(self, "_proc", None) is not None:
            try:
                self.result()
            except Exception:       # noqa: BLE001 - at collection time nothing may escape
                pass

    def result(self) -> dict[str, ca.Function] | None:
        """Wait for the compiler (if it runs) and load the library: name -> ``ca.external``, or ``None``."""
        if self._finished:
            return self._done
        self._finished = True
        if self._proc is not None:
            try:
                _, err = self._proc.communicate()
                if os.environ.get("TJFF_IDENT_COMPILE", "").strip().lower() == "verbose":
                    print(f"tjff-ocp: compiled {', '.join(f.name() for f in self.funcs.values())} ({self._kb} kB of C, "
                          f"{time.time() - self._t0:.1f} s) into {self._so.name}", file=sys.stderr, flush=True)
                if self._proc.returncode != 0:
                    _FAILED[0] = True
                    _note(f"the C compiler failed on a shooting interval ({err.decode(errors='replace').strip()[:120]}); "
                          "the fits use the SX virtual machine")
                    return None
                os.replace(self._so_tmp, self._so)
            except OSError as exc:
                self._fail_os(exc)
                return None
            finally:
                self._cleanup()
        try:
            out = {name: ca.external(name, str(self._so)) for name in self.funcs}
        except RuntimeError as exc:
            _note(f"compiled shooting interval {self._so} not usable ({str(exc).strip()[:80]}); the fits use the SX "
                  "virtual machine")
            return None
        _LOADED[self._key] = out
        self._done = out
        return out


def compile_start(funcs: dict[str, ca.Function]) -> PendingCompile:
    """Start compiling ``funcs`` as :func:`compile_functions` does, without waiting for the compiler (a process
    of its own): the caller computes meanwhile and calls ``.result()`` when it needs the library."""
    return PendingCompile(funcs)


def _wait_for_other(d: Path, key: str) -> bool:
    """Claim the compile of ``key`` (False: compile it here), or wait for the process that claimed it
    (two fit workers that need the same library at once: one compiles, the other waits for the file;
    True once it is there). A claim older than :data:`STALE_LOCK` seconds is taken over."""
    lock = d / f"{key}.lock"
    try:
        d.mkdir(parents=True, exist_ok=True)
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        return False
    except FileExistsError:
        pass
    except OSError:
        return False
    t0 = time.time()
    while time.time() - t0 < STALE_LOCK:
        if (d / f"{key}.so").is_file():
            return True
        if not lock.exists():
            return (d / f"{key}.so").is_file()
        time.sleep(0.05)
    return False


#: Seconds after which another process's claim to compile a library is ignored.
STALE_LOCK = 60.0


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """``f`` under another name (the library's symbol)."""
    if f.is_a("SXFunction"):
        return ca.Function(name, f.sx_in(), f.call(f.sx_in()), f.name_in(), f.name_out())
    return ca.Function(name, f.mx_in(), f.call(f.mx_in()), f.name_in(), f.name_out())
