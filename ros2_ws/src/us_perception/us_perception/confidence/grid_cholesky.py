"""Multifrontal Cholesky specialised to the confidence-map lattice (the fast mode's solver).

CHOLMOD is a general sparse solver: on this 2-D lattice most of its time goes to bookkeeping
around thousands of small supernodes. Here the pattern is a fixed grid, so everything that
depends only on it is worked out once per image shape, in numpy: the nested-dissection tree of
fronts (ordering.py), each front's variables, where each matrix value lands in its front and
where each front's update lands in its parent. The per-frame numeric work (assemble, extend-add,
dense partial Cholesky through BLAS / LAPACK, triangular solves) is a small C kernel,
grid_cholesky.c. The arithmetic is that of any Cholesky factorisation in float64, so the solution
equals CHOLMOD's to round-off (~1e-11 on confidence maps).

The kernel is compiled on first use with the system C compiler (`cc`, override with $CC) into a
cache directory ($US_PERCEPTION_CACHE, else $XDG_CACHE_HOME/us_perception, else
~/.cache/us_perception), keyed by a hash of its source and flags, and loaded with ctypes.
BLAS / LAPACK come from scipy (scipy.linalg.cython_blas / cython_lapack), so nothing is linked
at build time. `kernel_available()` says whether this worked; without a compiler the fast mode
falls back to CHOLMOD (mapper.py).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
import threading
from functools import lru_cache
from pathlib import Path

import numpy as np

from .lattice import LatticePattern
from .ordering import dissection_fronts, front_boundary

SOURCE = Path(__file__).with_name("grid_cholesky.c")
CFLAGS = ("-O3", "-march=native", "-fPIC", "-shared", "-fno-math-errno")
_BUILD_LOCK = threading.Lock()

_I32 = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
_I64 = np.ctypeslib.ndpointer(np.int64, flags="C_CONTIGUOUS")
_F64 = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")


class KernelUnavailable(RuntimeError):
    """The C kernel could not be compiled or loaded (the message says why)."""


def cache_dir() -> Path:
    """Where compiled kernels are kept."""
    if os.environ.get("US_PERCEPTION_CACHE"):
        return Path(os.environ["US_PERCEPTION_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "us_perception"


def _capsule_pointer(module: object, name: str) -> int:
    """Address of a scipy cython_blas / cython_lapack function (its PyCapsule in __pyx_capi__)."""
    capsule = module.__pyx_capi__[name]  # type: ignore[attr-defined]
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype, get_pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return int(get_pointer(capsule, get_name(capsule)))


def _compile(target: Path) -> None:
    compiler = os.environ.get("CC", "cc")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        result = subprocess.run([compiler, *CFLAGS, "-o", tmp, str(SOURCE)], capture_output=True, text=True)
        if result.returncode != 0:
            raise KernelUnavailable(f"{compiler} failed on {SOURCE.name}: {result.stderr.strip()[:500]}")
        os.replace(tmp, target)  # atomic: concurrent builders (pool workers) never see a partial file
    except FileNotFoundError as exc:
        raise KernelUnavailable(f"no C compiler '{compiler}' to build {SOURCE.name}") from exc
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@lru_cache(maxsize=1)
def _kernel() -> ctypes.CDLL:
    from scipy.linalg import cython_blas, cython_lapack

    digest = hashlib.sha256(SOURCE.read_bytes() + " ".join(CFLAGS).encode()).hexdigest()[:16]
    target = cache_dir() / f"grid_cholesky-{digest}.so"
    with _BUILD_LOCK:
        if not target.exists():
            _compile(target)
    try:
        lib = ctypes.CDLL(str(target))
    except OSError as exc:
        raise KernelUnavailable(f"cannot load {target}: {exc}") from exc
    lib.gc_set_blas.restype = None
    lib.gc_set_blas.argtypes = [ctypes.c_void_p] * 3
    lib.gc_set_blas(_capsule_pointer(cython_lapack, "dpotrf"), _capsule_pointer(cython_blas, "dtrsm"),
                    _capsule_pointer(cython_blas, "dsyrk"))
    lib.gc_factorise.restype = ctypes.c_int
    lib.gc_factorise.argtypes = [ctypes.c_int, _F64, _I32, _I32, _I32, _I32, _I32, _I32, _I32, _I32, _I32, _I32,
                                 _I32, _I64, _F64, _F64, _F64, _I64, _I32]
    lib.gc_solve.restype = None
    lib.gc_solve.argtypes = [ctypes.c_int, _I32, _I32, _I32, _I32, _I64, _F64, _F64, _F64]
    return lib


def kernel_available() -> bool:
    """True if the C kernel is built (or can be built now) and loads."""
    try:
        _kernel()
    except KernelUnavailable:
        return False
    return True


class GridCholesky:
    """Solves A x = b for the lower-triangular CSC pattern of one LatticePattern (not thread-safe).

    Same interface as solver.LaplacianSolver: `factorise(values)`, `apply_inverse(rhs)`,
    `solve(values, rhs)`. Raises KernelUnavailable if the C kernel cannot be built.
    """

    def __init__(self, pattern: LatticePattern, leaf_size: int = 16) -> None:
        self._lib = _kernel()
        self.pattern = pattern
        rows, cols = pattern.height - 2, pattern.width
        fronts = dissection_fronts(rows, cols, leaf_size)
        n = pattern.n_unknowns
        elimination = np.empty(n, dtype=np.int64)
        elimination[np.concatenate([f.separator for f in fronts])] = np.arange(n)
        owner = np.empty(n, dtype=np.int64)
        variables = []
        for k, front in enumerate(fronts):
            owner[front.separator] = k
            boundary = front_boundary(front, rows, cols)
            variables.append(np.concatenate([front.separator, boundary[np.argsort(elimination[boundary])]]))
        sep = np.array([f.separator.size for f in fronts], dtype=np.int32)
        size = np.array([v.size for v in variables], dtype=np.int64)
        self._sep, self._bnd = sep, (size - sep).astype(np.int32)
        self._n_fronts = len(fronts)
        self._vars_ptr = np.concatenate([[0], np.cumsum(size)]).astype(np.int32)
        self._vars = np.concatenate(variables).astype(np.int32)
        self._factor_ptr = np.concatenate([[0], np.cumsum(size * sep)]).astype(np.int64)
        self._factor = np.empty(int(self._factor_ptr[-1]))
        self._trailing = np.empty(max(int(self._bnd.max()), 1) ** 2)
        self._work = np.empty(int(size.max()))
        self._assembly(pattern, owner, elimination, variables, size)
        self._extend_add(fronts, elimination, variables)
        self._factorised = False

    def _assembly(self, pattern: LatticePattern, owner: np.ndarray, elimination: np.ndarray,
                  variables: list[np.ndarray], size: np.ndarray) -> None:
        """Front and in-front position (column-major, lower triangle, see gc_factorise) of every CSC value slot."""
        i, j = pattern.rows, pattern.cols
        front = np.minimum(owner[i], owner[j])  # the front that eliminates the first of the two
        slots = np.argsort(front, kind="stable")
        bounds = np.searchsorted(front[slots], np.arange(self._n_fronts + 1))
        positions = np.empty(slots.size, dtype=np.int64)
        for f in range(self._n_fronts):
            ks = slots[bounds[f] : bounds[f + 1]]
            keys = elimination[variables[f]]  # ascending: separator first, boundary sorted
            pi = np.searchsorted(keys, elimination[i[ks]])
            pj = np.searchsorted(keys, elimination[j[ks]])
            row, col = np.maximum(pi, pj), np.minimum(pi, pj)
            s, b = int(self._sep[f]), int(self._bnd[f])
            # column < s: block P (m x s); else block Q (b x b), encoded as -1 - index
            positions[bounds[f] : bounds[f + 1]] = np.where(
                col < s, row + col * size[f], -1 - ((row - s) + (col - s) * b))
        self._asm_ptr = bounds.astype(np.int32)
        self._asm_slot = slots.astype(np.int32)
        self._asm_pos = positions.astype(np.int32)

    def _extend_add(self, fronts: list, elimination: np.ndarray, variables: list[np.ndarray]) -> None:
        """Positions of each front's boundary variables in its parent, and the update stack's size."""
        parent = np.full(self._n_fronts, -1, dtype=np.int64)
        pending: list[int] = []
        for f, front in enumerate(fronts):
            for _ in range(front.n_children):
                parent[pending.pop()] = f
            pending.append(f)
        rel = []
        for f in range(self._n_fronts):
            boundary = variables[f][self._sep[f] :]
            if boundary.size:
                rel.append(np.searchsorted(elimination[variables[parent[f]]], elimination[boundary]))
            else:
                rel.append(np.zeros(0, dtype=np.int64))
        self._ext_ptr = np.concatenate([[0], np.cumsum([r.size for r in rel])]).astype(np.int32)
        self._ext_rel = np.concatenate(rel).astype(np.int32)
        # The same positions as runs of consecutive ones: starts (plus the end) and parent positions.
        starts, dsts = [], []
        for r in rel:
            first = np.flatnonzero(np.diff(r) != 1) + 1 if r.size else np.zeros(0, dtype=np.int64)
            begin = np.concatenate([[0], first]) if r.size else np.zeros(0, dtype=np.int64)
            starts.append(np.concatenate([begin, [r.size]]))
            dsts.append(r[begin])
        self._run_ptr = np.concatenate([[0], np.cumsum([a.size for a in starts])]).astype(np.int32)
        self._run_start = np.concatenate(starts).astype(np.int32)
        self._run_dst = np.concatenate(dsts).astype(np.int32)
        self._n_children = np.array([f.n_children for f in fronts], dtype=np.int32)
        # Peak of the update stack over the postorder walk.
        stack: list[int] = []
        peak = 0
        for f, front in enumerate(fronts):
            for _ in range(front.n_children):
                stack.pop()
            stack.append(int(self._bnd[f]) ** 2)
            peak = max(peak, sum(stack))
        self._stack = np.empty(max(peak, 1))
        self._stack_offsets = np.empty(self._n_fronts + 1, dtype=np.int64)
        self._stack_fronts = np.empty(self._n_fronts + 1, dtype=np.int32)

    def factorise(self, values: np.ndarray) -> None:
        """Numeric Cholesky factorisation of A with new lower-triangle values (CSC slot order)."""
        vals = np.ascontiguousarray(values, dtype=np.float64)
        if vals.shape != (self.pattern.rows.size,):
            raise ValueError(f"expected {self.pattern.rows.size} matrix values, got shape {vals.shape}")
        status = self._lib.gc_factorise(
            self._n_fronts, vals, self._sep, self._bnd, self._asm_ptr, self._asm_slot, self._asm_pos,
            self._ext_ptr, self._ext_rel, self._run_ptr, self._run_start, self._run_dst, self._n_children,
            self._factor_ptr, self._factor, self._trailing, self._stack, self._stack_offsets, self._stack_fronts)
        self._factorised = status == 0
        if status != 0:
            raise ValueError(f"confidence-map matrix is not positive definite (front {-status - 1})")

    def apply_inverse(self, rhs: np.ndarray) -> np.ndarray:
        """x = A^-1 rhs with the current factor (float64, n_unknowns)."""
        if not self._factorised:
            raise RuntimeError("factorise() must succeed before apply_inverse()")
        x = np.array(rhs, dtype=np.float64, copy=True).ravel()
        if x.size != self.pattern.n_unknowns:
            raise ValueError(f"expected a right-hand side of {self.pattern.n_unknowns} values, got {x.size}")
        self._lib.gc_solve(self._n_fronts, self._sep, self._bnd, self._vars_ptr, self._vars, self._factor_ptr,
                           self._factor, x, self._work)
        return x

    def solve(self, values: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Refactorise with new lower-triangle values and return x = A^-1 rhs."""
        self.factorise(values)
        return self.apply_inverse(rhs)
