"""One BLAS thread for the models' linear algebra, whatever the environment says.

The matrices here are small (a few hundred rows): a threaded BLAS only adds wake-ups, and on a
machine shared with the other nodes its threads fight theirs (measured: fitting 50 demos took
17.9 ms in a plain process against 4.4 ms with OPENBLAS_NUM_THREADS=1). So the public methods
that factorise or solve run under `one_blas_thread`, which limits every BLAS library loaded in
the process (numpy's and scipy's OpenBLAS) for the call and restores the caller's settings after
it (threadpoolctl, about 10 us a call). A caller's own threaded BLAS work is not affected.
"""
from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TypeVar

import scipy.linalg  # noqa: F401  (loads scipy's BLAS before the libraries are listed)
from threadpoolctl import ThreadpoolController

F = TypeVar("F", bound=Callable)
_controller: ThreadpoolController | None = None
_modules_seen = -1  # len(sys.modules) when the controller listed the libraries


def _loaded_libraries() -> ThreadpoolController:
    """The controller of every BLAS loaded now: listed again (a few ms) once a module was imported
    since, since an import can load another BLAS (torch brings its own) that must be limited too."""
    global _controller, _modules_seen
    if _controller is None or len(sys.modules) != _modules_seen:
        _controller, _modules_seen = ThreadpoolController(), len(sys.modules)
    return _controller


def one_blas_thread(func: F) -> F:
    """Decorator: the wrapped call runs with every loaded BLAS limited to one thread."""
    @functools.wraps(func)
    def limited(*args, **kwargs):
        with _loaded_libraries().limit(limits=1, user_api="blas"):
            return func(*args, **kwargs)
    return limited  # type: ignore[return-value]
