"""Structure-exploiting NLP assembly: derivatives derived once per block type, reused per instance.

A transcribed optimal-control problem is a sum of many identical small pieces (one collocation
interval, one boundary condition, ...). Differentiating the whole expanded graph (what ``nlpsol``
does by default) re-derives the same expressions once per interval and dominates the build time.
Here every piece is a *block*: a small SX function ``fun(z, q) -> (g, f)`` of a few decision
variables ``z = w[z_idx]`` and parameters ``q``, contributing constraint rows ``g`` and an objective
term ``f``. For each block type the Jacobian of ``g`` and the Hessian of ``sigma f + lam' g`` are
derived once (small SX), evaluated for all instances by ``map``, and scattered into the global
sparse matrices. The resulting ``nlp_jac_g``, ``nlp_hess_l`` and ``nlp_grad_f`` functions are
expanded SX (fast to evaluate) and are handed to ``nlpsol`` so it does no AD of its own.
"""
from __future__ import annotations

import hashlib
import os
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

__all__ = ["BlockGroup", "Assembler"]


@dataclass
class BlockGroup:
    """Instances of one block type.

    Attributes
    ----------
    fun
        ``ca.Function`` (z[nz], q[nq]) -> (g[ng], f[1]) (SX).
    z_idx
        (n_inst, nz) indices into the decision vector (unique within a row).
    q
        (nq, n_inst) SX/DM parameter values per instance (may be 0 rows).
    """

    fun: ca.Function
    z_idx: np.ndarray
    q: ca.SX


class Assembler:
    """Collect block groups and build g, f and their derivative functions."""

    def __init__(self, n_w: int, n_p: int, sym: str = "MX"):
        self.S = ca.MX if sym == "MX" else ca.SX
        self.w = self.S.sym("w", n_w)
        self.p = self.S.sym("p", n_p)
        self.n_w, self.n_p = n_w, n_p
        self.groups: list[BlockGroup] = []
        self._row_start: list[int] = []
        self.n_g = 0

    def add(self, fun: ca.Function, z_idx: np.ndarray, q: ca.SX | ca.DM | None = None) -> tuple[int, int]:
        """Register a group; returns (first row, number of rows) of its constraint rows (pre-ordering)."""
        z_idx = np.atleast_2d(np.asarray(z_idx, dtype=int))
        n_inst = z_idx.shape[0]
        srt = np.sort(z_idx, axis=1)
        if z_idx.size and np.any(srt[:, 1:] == srt[:, :-1]):  # one sort for all instances
            raise ValueError(f"block {fun.name()}: a decision variable appears twice in one instance")
        if q is None:
            q = self.S(0, n_inst)
        self.groups.append(BlockGroup(fun, z_idx, self.S(q) if isinstance(q, ca.DM) else q))
        start = self.n_g
        self._row_start.append(start)
        n_rows = fun.size1_out(0) * n_inst
        self.n_g += n_rows
        return start, n_rows

    def _inputs(self, grp: BlockGroup) -> tuple[ca.SX, ca.SX]:
        Z = ca.reshape(self.w[grp.z_idx.ravel().tolist()], grp.z_idx.shape[1], grp.z_idx.shape[0])
        return Z, grp.q

    def build(self, perm: np.ndarray) -> dict[str, ca.Function | ca.SX]:
        """g (rows reordered by ``perm``: new row r is old row perm[r]), f and derivative functions."""
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        w, p = self.w, self.p
        S = self.S
        lam_g = S.sym("lam_g", self.n_g)
        lam_f = S.sym("lam_f")
        g_parts, f_total = [], S(1, 1)
        gc_parts, fc_total = [], S(1, 1)
        jr, jc, jv = [], [], []
        hr, hc, hv = [], [], []
        gr_c, gr_v = [], []
        # per block type: the function evaluated and its local derivative functions (derived once
        # per block type and reused by the next transcription of the same blocks, e.g. on a refined
        # mesh; compiled C from the on-disk cache where there is one, :mod:`tjff_ocp.ocp.compiled`)
        evals = _block_functions([grp.fun for grp in self.groups])
        for grp, start, (fun_eval, derivs) in zip(self.groups, self._row_start, evals):
            fun = grp.fun
            n_inst, nz = grp.z_idx.shape
            ng = fun.size1_out(0)
            nq = fun.size1_in(1)
            Z, Q = self._inputs(grp)
            G, F = _map(fun, n_inst)(Z, Q)
            if ng:
                g_parts.append(ca.vec(G))
            f_total = f_total + ca.sum2(F)
            if fun_eval is not fun:  # compiled: g and f of the derivative functions (the NLP's own g
                # and f stay SX, which CasADi differentiates for its multiplier of the parameters)
                Gc, Fc = _map(fun_eval, n_inst)(Z, Q)
            else:
                Gc, Fc = G, F
            if ng:
                gc_parts.append(ca.vec(Gc))
            fc_total = fc_total + ca.sum2(Fc)
            (Jf, jrc), (Gf, grc), (Hf, hrc) = derivs
            old_rows = start + np.arange(n_inst)[:, None] * ng  # (n_inst, 1)
            if Jf is not None:
                r, c = jrc
                jv.append(ca.vec(_map(Jf, n_inst)(Z, Q)))
                jr.append(inv[(old_rows + np.asarray(r)[None, :]).ravel()])
                jc.append(grp.z_idx[:, np.asarray(c)].ravel())
            if Gf is not None:
                r, c = grc
                gr_v.append(ca.vec(_map(Gf, n_inst)(Z, Q)))
                gr_c.append(grp.z_idx[:, np.asarray(c)].ravel())
            if Hf is not None:
                r, c = hrc
                if ng:
                    LAM = ca.reshape(lam_g[inv[(old_rows + np.arange(ng)[None, :]).ravel()].tolist()], ng, n_inst)
                else:
                    LAM = S(0, n_inst)
                hv.append(ca.vec(_map(Hf, n_inst)(Z, Q, LAM, ca.repmat(lam_f, 1, n_inst))))
                a = grp.z_idx[:, np.asarray(r)].ravel()
                b = grp.z_idx[:, np.asarray(c)].ravel()
                hr.append(np.minimum(a, b))
                hc.append(np.maximum(a, b))
        g = ca.vertcat(*g_parts) if g_parts else S(0, 1)
        g = g[perm.tolist()] if self.n_g else g
        gc = ca.vertcat(*gc_parts) if gc_parts else S(0, 1)
        gc = gc[perm.tolist()] if self.n_g else gc
        n_w = self.n_w
        # Jacobian: no duplicate entries (each row belongs to one instance, z unique per instance)
        J = _sparse(np.concatenate(jr) if jr else np.zeros(0, int), np.concatenate(jc) if jc else np.zeros(0, int),
                    ca.vertcat(*jv) if jv else S(0, 1), self.n_g, n_w, S)
        grad = _sparse(np.concatenate(gr_c) if gr_c else np.zeros(0, int), np.zeros(sum(len(c) for c in gr_c), int),
                       ca.vertcat(*gr_v) if gr_v else S(0, 1), n_w, 1, S)
        H = _sparse(np.concatenate(hr) if hr else np.zeros(0, int), np.concatenate(hc) if hc else np.zeros(0, int),
                    ca.vertcat(*hv) if hv else S(0, 1), n_w, n_w, S)
        return {
            "g": g, "f": f_total,
            "grad_f": ca.Function("nlp_grad_f", [w, p], [fc_total, ca.densify(grad)], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [w, p], [gc, J], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"],
                                    ["triu_hess_gamma_x_x"]),
        }


def _threads() -> int:
    """Threads of a block group's evaluation: ``$TJFF_OCP_THREADS``, default 1 (serial)."""
    try:
        return max(1, int(os.environ.get("TJFF_OCP_THREADS", "1")))
    except ValueError:
        return 1


#: groups with fewer instances than this are evaluated serially whatever the thread count
MIN_THREADED_INSTANCES = 8


def _map(f: ca.Function, n: int) -> ca.Function:
    """``f`` mapped over ``n`` instances: serial, or on :func:`_threads` threads for a large group
    (the same operations per instance, so the same values to the bit)."""
    nt = _threads()
    if nt > 1 and n >= MIN_THREADED_INSTANCES:
        return f.map(n, "thread", nt)
    return f.map(n)


_DERIVATIVES: "OrderedDict[str, tuple]" = OrderedDict()
_DERIVATIVES_SIZE = 64  # block types: two or three problem structures (25 for the water exit), a few MB each


_COMPILED: "OrderedDict[str, tuple]" = OrderedDict()  # key -> compiled (fun, derivatives), this process


def _block_key(fun: ca.Function) -> str:
    """SHA-1 of a block's serialization: equal for blocks with the same operations."""
    return hashlib.sha1(fun.serialize().encode()).hexdigest()


def _block_functions(funs: list[ca.Function]) -> list[tuple[ca.Function, tuple]]:
    """Per block: the function to evaluate and its derivatives (as :func:`_block_derivatives`),
    compiled where the on-disk cache has them (or, with ``TJFF_OCP_COMPILE=1``, after compiling the
    missing ones), else the SX functions."""
    from tjff_ocp.ocp import compiled

    use = compiled.mode()
    keys = [_block_key(f) for f in funs]
    out: list[tuple[ca.Function, tuple] | None] = [None] * len(funs)
    missing: dict[str, int] = {}
    for i, (f, key) in enumerate(zip(funs, keys)):
        hit = _COMPILED.get(key) if use != "off" else None
        if hit is None and use != "off":
            hit = compiled.load_block(key)
            if hit is not None:
                _remember(_COMPILED, key, hit)
        if hit is not None:
            out[i] = hit
        else:
            out[i] = (f, _block_derivatives(f, key))
            missing.setdefault(key, i)
            if use == "auto":  # a hot block: compiled in the background after the command's results
                compiled.note_missing(key, f, out[i][1])
    if use == "compile" and missing:
        built = compiled.compile_blocks([(key, funs[i], out[i][1]) for key, i in missing.items()])
        for key, hit in built.items():
            _remember(_COMPILED, key, hit)
        out = [_COMPILED.get(key, o) if key in built else o for key, o in zip(keys, out)]
    return out  # type: ignore[return-value]


def _remember(memo: "OrderedDict[str, tuple]", key: str, value: tuple) -> None:
    memo[key] = value
    memo.move_to_end(key)
    while len(memo) > _DERIVATIVES_SIZE:
        memo.popitem(last=False)


def _block_derivatives(fun: ca.Function, key: str | None = None) -> tuple:
    """``((Jf, (r, c)), (Gf, (r, c)), (Hf, (r, c)))`` of a block: the nonzeros of the constraint
    Jacobian, the objective gradient and the upper triangle of the Lagrangian's Hessian as SX
    functions with their triplets (``(None, None)`` where empty). Memoized on the block's
    serialization (``key``, :func:`_block_key`), so an identical block (the same interval on a
    refined mesh) is not derived again."""
    key = key or _block_key(fun)
    hit = _DERIVATIVES.get(key)
    if hit is not None:
        _DERIVATIVES.move_to_end(key)
        return hit
    nz, nq, ng = fun.size1_in(0), fun.size1_in(1), fun.size1_out(0)
    z = ca.SX.sym("z", nz)
    q = ca.SX.sym("q", nq)
    lam = ca.SX.sym("lam", ng)
    sig = ca.SX.sym("sig")
    gb, fb = fun(z, q)
    jac: tuple = (None, None)
    if ng:
        Jb = ca.jacobian(gb, z)
        r, c = Jb.sparsity().get_triplet()
        if len(r):
            jac = (ca.Function("jb", [z, q], [ca.vertcat(*Jb.nonzeros())]), (r, c))
    grad: tuple = (None, None)
    gf = ca.jacobian(fb, z)
    r, c = gf.sparsity().get_triplet()
    if len(c):
        grad = (ca.Function("gfb", [z, q], [ca.vertcat(*gf.nonzeros())]), (r, c))
    hess: tuple = (None, None)
    Lb = sig * fb + (ca.dot(lam, gb) if ng else 0)
    Hb = ca.triu(ca.hessian(Lb, z)[0])
    r, c = Hb.sparsity().get_triplet()
    if len(r):
        hess = (ca.Function("hb", [z, q, lam, sig], [ca.vertcat(*Hb.nonzeros())]), (r, c))
    out = (jac, grad, hess)
    _DERIVATIVES[key] = out
    while len(_DERIVATIVES) > _DERIVATIVES_SIZE:
        _DERIVATIVES.popitem(last=False)
    return out


def _sparse(rows: np.ndarray, cols: np.ndarray, vals, n_rows: int, n_cols: int, S=ca.SX):
    """Sparse SX/MX matrix from triplets, summing duplicates (column-major nonzero order)."""
    if rows.size == 0:
        return S(n_rows, n_cols)
    key = cols.astype(np.int64) * n_rows + rows.astype(np.int64)
    uniq, inverse = np.unique(key, return_inverse=True)
    ur, uc = (uniq % n_rows).astype(int), (uniq // n_rows).astype(int)
    sp = ca.Sparsity.triplet(n_rows, n_cols, ur.tolist(), uc.tolist())
    if uniq.size == key.size:
        order = np.empty(key.size, dtype=int)
        order[inverse] = np.arange(key.size)
        nz = vals[order.tolist()]
    else:
        A = ca.DM.triplet(inverse.tolist(), list(range(key.size)), [1.0] * key.size, uniq.size, key.size)
        nz = ca.mtimes(A, vals)
    return ca.SX(sp, nz) if S is ca.SX else ca.sparsity_cast(nz, sp)
