"""One BLAS thread for the models' linear algebra, whatever the environment says.

The matrices here are small (a few hundred rows): a threaded BLAS only adds wake-ups, and on a
machine shared with the other nodes its threads fight theirs (measured: fitting 50 demos took
17.9 ms in a plain process against 4.4 ms with OPENBLAS_NUM_THREADS=1). So the public methods
that factorise or solve run under `one_blas_thread`, which limits every BLAS library loaded in
the process (numpy's and scipy's OpenBLAS) for the call and restores the caller's settings after
it (threadpoolctl, about 10 us a call). A caller's own threaded BLAS work is not affected.
"""
from __future__ import annotations

import scipy.linalg  # noqa: F401  (loads scipy's BLAS before the libraries are listed)
from threadpoolctl import ThreadpoolController

_CONTROLLER = ThreadpoolController()

one_blas_thread = _CONTROLLER.wrap(limits=1, user_api="blas")
"""Decorator: the wrapped call runs with every loaded BLAS limited to one thread."""
