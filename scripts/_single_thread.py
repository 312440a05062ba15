"""One BLAS/OpenMP thread per process; the benchmark scripts import this before numpy.

Timings of single calls are then comparable across machines, and parallel episode
workers do not oversubscribe the cores. An explicit setting in the environment wins.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
