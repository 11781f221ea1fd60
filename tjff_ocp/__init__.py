"""tjff-ocp: optimal control, trajectory planning and model identification for the TJ-FlyingFish.

The linear algebra under IPOPT (MUMPS on OpenBLAS) runs single-threaded unless the user sets the
thread variables: with threaded BLAS the rounding, and so the iterates and IPOPT's iteration count,
depend on the machine's core count (the warm re-solve of the water exit took 9 iterations with one
thread and 11 with two on the same machine), and on 2 cores the extra threads cost about 6 s of
system time on the main job without shortening it (BENCHMARKS.md, "Startup and overhead"). The
variables are read when IPOPT's libraries are first loaded, i.e. at the first solve.
"""
import os as _os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
del _os, _var
