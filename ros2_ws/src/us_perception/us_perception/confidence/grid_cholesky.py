"""Multifrontal Cholesky specialised to the confidence-map lattice (the fast mode's solver).

CHOLMOD is a general sparse solver: on this 2-D lattice most of its time goes to bookkeeping
around thousands of small supernodes. Here the pattern is a fixed grid, so everything that
depends only on it is worked out once per image shape, in numpy: the nested-dissection tree of
fronts (ordering.py), each front's variables, where each edge weight lands in its front and
where each front's update lands in its parent. The per-frame numeric work (assemble, extend-add,
dense partial Cholesky through BLAS / LAPACK, triangular solves) is a small C kernel,
grid_cholesky.c. The arithmetic is that of any Cholesky factorisation in float64, so the solution
equals CHOLMOD's to round-off (~1e-11 on confidence maps).

The kernel is compiled on first use with the system C compiler (`cc`, override with $CC) into a
cache directory ($US_PERCEPTION_CACHE, else $XDG_CACHE_HOME/us_perception, else
~/.cache/us_perception) and loaded with ctypes. It is built for the compiler's portable baseline
(no -march=native: measured, native code gains nothing here, as the time goes to BLAS, which picks
its kernels for the CPU at run time). The cache key is what the binary depends on
(`kernel_build_key`): the source, the flags, the compiler and its version, the machine and the
instruction-set extensions the compiler targets with those flags; a binary is loaded only when
its recorded key equals this machine's and this CPU has every extension it was built for, so a
cache shared between machines (a home directory, a Docker layer) never runs foreign code.
BLAS / LAPACK come from scipy (scipy.linalg.cython_blas / cython_lapack), so nothing is linked
at build time; the kernel's BLAS calls run on one BLAS thread whatever the environment says
(the kernel brings its own two threads; a threaded BLAS under them only contends).
`kernel_available()` says whether this worked; without a compiler the fast mode falls back to
CHOLMOD (mapper.py).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import platform
import re
import subprocess
import tempfile
import threading
import zipfile
from functools import lru_cache
from pathlib import Path

import numpy as np
from threadpoolctl import ThreadpoolController

from .image import attenuation_profile
from .lattice import EPS, WEIGHT_FLOOR, LatticePattern, family_offsets, incident_edges, inner_edges, lattice_pattern
from .ordering import dissection_fronts, front_boundary

SOURCE = Path(__file__).with_name("grid_cholesky.c")
CFLAGS = ("-O3", "-fPIC", "-shared", "-fno-math-errno", "-pthread")
LDLIBS = ("-lm",)
_BUILD_LOCK = threading.Lock()

_F64 = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
_INT_P = ctypes.POINTER(ctypes.c_int)
_LONG_P = ctypes.POINTER(ctypes.c_long)
_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


class _Plan(ctypes.Structure):
    """gc_plan of grid_cholesky.c: the pattern-only arrays (kept alive by the GridCholesky)."""

    _fields_ = [("n_fronts", ctypes.c_int)] + [
        (name, _INT_P) for name in ("sep", "bnd", "asm_ptr", "asm_src", "asm_pos", "ext_ptr", "ext_rel", "run_ptr",
                                    "run_start", "run_dst", "n_children", "vars_ptr", "vars")
    ] + [("factor_ptr", _LONG_P), ("split", ctypes.c_int), ("top", ctypes.c_int), ("n_owned_b", ctypes.c_int),
         ("n_shared_b", ctypes.c_int), ("owned_b", _INT_P), ("shared_b", _INT_P)]


class _Workspace(ctypes.Structure):
    """gc_workspace of grid_cholesky.c: one thread's buffers."""

    _fields_ = [(name, _DOUBLE_P) for name in ("trailing", "stack", "work", "x", "saved")] + [
        ("stack_offsets", _LONG_P), ("stack_fronts", _INT_P), ("top", ctypes.c_long), ("depth", ctypes.c_int)]


def _pointer(array: np.ndarray, kind: type) -> object:
    return array.ctypes.data_as(kind)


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


# Compiler macros that announce an instruction-set extension -> the CPU flag that provides it
# (x86: /proc/cpuinfo "flags"; aarch64: "Features").
_ISA_MACROS = {
    "__SSE3__": "pni", "__SSSE3__": "ssse3", "__SSE4_1__": "sse4_1", "__SSE4_2__": "sse4_2", "__POPCNT__": "popcnt",
    "__AVX__": "avx", "__AVX2__": "avx2", "__FMA__": "fma", "__F16C__": "f16c", "__BMI__": "bmi1", "__BMI2__": "bmi2",
    "__LZCNT__": "abm", "__MOVBE__": "movbe", "__AVX512F__": "avx512f", "__AVX512BW__": "avx512bw",
    "__AVX512CD__": "avx512cd", "__AVX512DQ__": "avx512dq", "__AVX512VL__": "avx512vl",
    "__ARM_FEATURE_SVE": "sve", "__ARM_FEATURE_SVE2": "sve2", "__ARM_FEATURE_SHA3": "sha3",
    "__ARM_FEATURE_DOTPROD": "asimddp", "__ARM_FEATURE_ATOMICS": "atomics",
}


def _compiler() -> str:
    return os.environ.get("CC", "cc")


def cpu_flags() -> frozenset[str] | None:
    """This CPU's feature flags as Linux reports them (/proc/cpuinfo), or None where it cannot tell."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    match = re.search(r"^(?:flags|Features)\s*:\s*(.*)$", text, re.MULTILINE)
    return frozenset(match.group(1).split()) if match else None


def kernel_build_key() -> dict[str, object]:
    """What the compiled kernel depends on: source, flags, compiler and version, machine, target ISA.

    Returns:
        A JSON-serialisable dict; its hash names the cached binary.

    Raises:
        KernelUnavailable: no working C compiler.
    """
    compiler = _compiler()
    try:
        version = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=30)
        macros = subprocess.run([compiler, *CFLAGS, "-dM", "-E", "-x", "c", os.devnull],
                                capture_output=True, text=True, timeout=30)
    except (FileNotFoundError, PermissionError, subprocess.TimeoutExpired) as exc:
        raise KernelUnavailable(f"no C compiler '{compiler}' to build {SOURCE.name}: {exc}") from exc
    if version.returncode != 0 or macros.returncode != 0:
        raise KernelUnavailable(f"'{compiler}' does not run: {(version.stderr or macros.stderr).strip()[:300]}")
    defined = set(re.findall(r"^#define (\w+)", macros.stdout, re.MULTILINE))
    return {
        "source_sha256": hashlib.sha256(SOURCE.read_bytes()).hexdigest(),
        "flags": list(CFLAGS + LDLIBS),
        "compiler": compiler,
        "compiler_version": version.stdout.strip().splitlines()[0] if version.stdout.strip() else "",
        "machine": platform.machine(),
        "target_isa": sorted(_ISA_MACROS[m] for m in defined if m in _ISA_MACROS),
    }


def _key_digest(key: dict[str, object]) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def _compile(target: Path) -> None:
    compiler = _compiler()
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


def load_kernel(directory: Path) -> tuple[ctypes.CDLL, Path]:
    """Build (if needed) and load the kernel for this machine from the cache ``directory``.

    The binary ``grid_cholesky-<key hash>.so`` sits beside a ``.json`` holding its build key; it is
    rebuilt unless that record equals `kernel_build_key()` here, and never loaded when this CPU
    lacks an extension it targets.

    Returns:
        The loaded library (BLAS not yet bound) and the path it was loaded from.

    Raises:
        KernelUnavailable: no compiler, the build failed, or the binary cannot run on this CPU.
    """
    key = kernel_build_key()
    flags = cpu_flags()
    missing = sorted(set(key["target_isa"]) - flags) if flags is not None else []  # type: ignore[arg-type]
    if missing:
        raise KernelUnavailable(f"{_compiler()} {' '.join(CFLAGS)} targets {', '.join(missing)}, "
                                "which this CPU lacks; set CC to a compiler that targets this CPU")
    target = directory / f"grid_cholesky-{_key_digest(key)}.so"
    record = target.with_suffix(".json")
    with _BUILD_LOCK:
        try:
            recorded = json.loads(record.read_text())
        except (OSError, ValueError):
            recorded = None
        if recorded != key or not target.exists():
            _compile(target)
            fd, tmp = tempfile.mkstemp(suffix=".json", dir=directory)
            with os.fdopen(fd, "w") as out:
                json.dump(key, out, indent=1, sort_keys=True)
            os.replace(tmp, record)
    try:
        return ctypes.CDLL(str(target)), target
    except OSError as exc:
        raise KernelUnavailable(f"cannot load {target}: {exc}") from exc


@lru_cache(maxsize=1)
def _kernel() -> ctypes.CDLL:
    from scipy.linalg import cython_blas, cython_lapack

    lib, _ = load_kernel(cache_dir())
    lib.gc_set_blas.restype = None
    lib.gc_set_blas.argtypes = [ctypes.c_void_p] * 3
    lib.gc_set_blas(_capsule_pointer(cython_lapack, "dpotrf"), _capsule_pointer(cython_blas, "dtrsm"),
                    _capsule_pointer(cython_blas, "dsyrk"))
    workspace = ctypes.POINTER(_Workspace)
    lib.gc_factorise.restype = ctypes.c_int
    lib.gc_factorise.argtypes = [ctypes.POINTER(_Plan), _F64, _F64, workspace, workspace, ctypes.c_int]
    lib.gc_edge_weights.restype = ctypes.c_int
    lib.gc_edge_weights.argtypes = [ctypes.c_int, ctypes.c_int, _F64, _F64, ctypes.c_double, ctypes.c_double,
                                    ctypes.c_double, ctypes.c_double, _F64, _F64, ctypes.c_int]
    lib.gc_solve.restype = ctypes.c_int
    lib.gc_solve.argtypes = [ctypes.POINTER(_Plan), _F64, _F64, ctypes.c_int, workspace, workspace, ctypes.c_int]
    return lib


@lru_cache(maxsize=1)
def _blas_controller() -> ThreadpoolController:
    """The BLAS libraries loaded in this process (scipy's, which the kernel calls), found once."""
    return ThreadpoolController()


def kernel_available() -> bool:
    """True if the C kernel is built (or can be built now) and loads."""
    try:
        _kernel()
    except KernelUnavailable:
        return False
    return True


class _PlanBuilder:
    """Works out the pattern-only arrays of gc_plan for one image shape (a few 100 ms at 256 x 256)."""

    def __init__(self, pattern: LatticePattern, leaf_size: int) -> None:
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
        self._arrays: dict[str, np.ndarray] = {}
        a = self._arrays
        a["sep"], a["bnd"] = sep, (size - sep).astype(np.int32)
        a["vars_ptr"] = np.concatenate([[0], np.cumsum(size)]).astype(np.int32)
        a["vars"] = np.concatenate(variables).astype(np.int32)
        a["factor_ptr"] = np.concatenate([[0], np.cumsum(size * sep)]).astype(np.int64)
        a["n_children"] = np.array([f.n_children for f in fronts], dtype=np.int32)
        self._assembly(pattern, owner, elimination, variables, size)
        parent = self._extend_add(fronts, elimination, variables)
        a["split_top"] = np.array(self._halves(fronts, parent, variables), dtype=np.int64)
        a["stack_size"] = np.array(self._stack_size, dtype=np.int64)
        a["n_weights"] = np.array(self._n_weights, dtype=np.int64)

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The plan's arrays by name (the gc_plan fields, plus split_top, stack_size, n_weights)."""
        return self._arrays

    def _assembly(self, pattern: LatticePattern, owner: np.ndarray, elimination: np.ndarray,
                  variables: list[np.ndarray], size: np.ndarray) -> None:
        """Where each edge weight goes: front and in-front position (column-major, lower triangle)
        of each entry of A, and its sources in the flat weight buffer (gc_plan's asm_* arrays)."""
        height, width = pattern.height, pattern.width
        # Position of every CSC slot of A in its front.
        i, j = pattern.rows, pattern.cols
        slot_front = np.minimum(owner[i], owner[j])  # the front that eliminates the first of the two
        slot_pos = np.empty(i.size, dtype=np.int64)
        order = np.argsort(slot_front, kind="stable")
        bounds = np.searchsorted(slot_front[order], np.arange(len(variables) + 1))
        sep, bnd = self._arrays["sep"], self._arrays["bnd"]
        for f in range(len(variables)):
            ks = order[bounds[f] : bounds[f + 1]]
            keys = elimination[variables[f]]  # ascending: separator first, boundary sorted
            pi = np.searchsorted(keys, elimination[i[ks]])
            pj = np.searchsorted(keys, elimination[j[ks]])
            row, col = np.maximum(pi, pj), np.minimum(pi, pj)
            s, b = int(sep[f]), int(bnd[f])
            # column < s: block P (m x s); else block Q (b x b), encoded as -1 - index
            slot_pos[ks] = np.where(col < s, row + col * size[f], -1 - ((row - s) + (col - s) * b))
        # Sources: + each incident edge's weight into the diagonal, - an inner edge's off the diagonal.
        unknown, edge = incident_edges(height, width)
        slots = [pattern.diag_slot[unknown]] + list(pattern.offdiag_slot)
        sources = [edge] + [-1 - inner for inner in inner_edges(height, width)]
        slot, src = np.concatenate(slots), np.concatenate(sources)
        by_front = np.argsort(slot_front[slot], kind="stable")
        slot, src = slot[by_front], src[by_front]
        self._arrays["asm_ptr"] = np.searchsorted(slot_front[slot], np.arange(len(variables) + 1)).astype(np.int32)
        self._arrays["asm_src"] = src.astype(np.int32)
        self._arrays["asm_pos"] = slot_pos[slot].astype(np.int32)
        self._n_weights = int(family_offsets(height, width)[-1])

    def _extend_add(self, fronts: list, elimination: np.ndarray, variables: list[np.ndarray]) -> np.ndarray:
        """Positions of each front's boundary variables in its parent, and the update stack's size.

        Returns each front's parent (-1 for the root)."""
        parent = np.full(len(fronts), -1, dtype=np.int64)
        pending: list[int] = []
        for f, front in enumerate(fronts):
            for _ in range(front.n_children):
                parent[pending.pop()] = f
            pending.append(f)
        sep = self._arrays["sep"]
        rel = []
        for f in range(len(fronts)):
            boundary = variables[f][sep[f] :]
            if boundary.size:
                rel.append(np.searchsorted(elimination[variables[parent[f]]], elimination[boundary]))
            else:
                rel.append(np.zeros(0, dtype=np.int64))
        self._arrays["ext_ptr"] = np.concatenate([[0], np.cumsum([r.size for r in rel])]).astype(np.int32)
        self._arrays["ext_rel"] = np.concatenate(rel).astype(np.int32)
        # The same positions as runs of consecutive ones: starts (plus the end) and parent positions.
        starts, dsts = [], []
        for r in rel:
            first = np.flatnonzero(np.diff(r) != 1) + 1 if r.size else np.zeros(0, dtype=np.int64)
            begin = np.concatenate([[0], first]) if r.size else np.zeros(0, dtype=np.int64)
            starts.append(np.concatenate([begin, [r.size]]))
            dsts.append(r[begin])
        self._arrays["run_ptr"] = np.concatenate([[0], np.cumsum([a.size for a in starts])]).astype(np.int32)
        self._arrays["run_start"] = np.concatenate(starts).astype(np.int32)
        self._arrays["run_dst"] = np.concatenate(dsts).astype(np.int32)
        # Peak of the update stack over the postorder walk (each thread's stack is at most this).
        stack: list[int] = []
        self._stack_size = 1
        for f, front in enumerate(fronts):
            for _ in range(front.n_children):
                stack.pop()
            stack.append(int(self._arrays["bnd"][f]) ** 2)
            self._stack_size = max(self._stack_size, sum(stack))
        return parent

    def _halves(self, fronts: list, parent: np.ndarray, variables: list[np.ndarray]) -> tuple[int, int]:
        """(split, top) of gc_plan: the root's two subtrees [0, split) and [split, top), or (0, 0)."""
        root = len(fronts) - 1
        children = np.flatnonzero(parent == root)
        if fronts[root].n_children != 2:
            self._arrays["owned_b"] = self._arrays["shared_b"] = np.zeros(0, dtype=np.int32)
            return 0, 0
        split, top = int(children[0]) + 1, root
        owned = np.concatenate([fronts[f].separator for f in range(split, top)])
        touched = np.unique(np.concatenate(variables[split:top]))
        self._arrays["owned_b"] = owned.astype(np.int32)
        self._arrays["shared_b"] = np.setdiff1d(touched, owned).astype(np.int32)
        return split, top

def _source_digest() -> str:
    """Hash of the code a cached plan depends on (a changed ordering or layout invalidates it)."""
    here = Path(__file__).parent
    text = b"".join((here / name).read_bytes() for name in ("ordering.py", "lattice.py", "grid_cholesky.py"))
    return hashlib.sha256(text).hexdigest()[:16]


@lru_cache(maxsize=4)
def plan_arrays(height: int, width: int, leaf_size: int = 16) -> dict[str, np.ndarray]:
    """The (read-only) plan of an H x W image: from memory, else from the disk cache, else built and saved.

    Args:
        height: image rows H.
        width: image columns W.
        leaf_size: the largest leaf of the nested dissection (unknowns).

    Returns:
        The plan's arrays by name (read-only); an unwritable cache only costs a rebuild next time.
    """
    path = cache_dir() / "plans" / f"grid-plan-{height}x{width}-leaf{leaf_size}-{_source_digest()}.npz"
    arrays: dict[str, np.ndarray] | None = None
    if path.is_file():
        try:
            with np.load(path) as stored:
                arrays = {name: stored[name] for name in stored.files}
        except (OSError, ValueError, zipfile.BadZipFile):
            arrays = None  # unreadable (a partial write by an older version, a full disk): rebuild it
    if arrays is None:
        arrays = _PlanBuilder(lattice_pattern(height, width), leaf_size).arrays
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".npz", dir=path.parent)
            with os.fdopen(fd, "wb") as out:
                np.savez(out, **arrays)
            os.replace(tmp, path)  # atomic: concurrent builders never see a partial file
        except OSError:
            pass  # a read-only cache only costs the rebuild next time
    for array in arrays.values():
        array.setflags(write=False)
    return arrays


class GridCholesky:
    """Solves A x = b for the lower-triangular CSC pattern of one LatticePattern (not thread-safe).

    `factorise(weights)`, `apply_inverse(rhs)`, `solve(weights, rhs)`, like solver.LaplacianSolver
    but fed the image's edge weights (the flat buffer of lattice.edge_weight_buffer) instead of the
    matrix values: the kernel adds up the diagonal itself.

    Args:
        pattern: the lattice pattern of the image shape.
        leaf_size: the largest leaf of the nested dissection (unknowns).
        threads: 1, or 2 to factorise and solve the two halves of the image (the two subtrees below
            the first cut) at once on two threads; the result equals ``threads`` = 1 to ~1e-15 (only
            the order of one sum in the forward solve differs).

    Raises:
        KernelUnavailable: the C kernel cannot be built.
        ValueError: ``threads`` is not 1 or 2.
    """

    def __init__(self, pattern: LatticePattern, leaf_size: int = 16, threads: int = 1) -> None:
        if threads not in (1, 2):
            raise ValueError(f"threads must be 1 or 2, got {threads}")
        self._lib = _kernel()
        self.pattern, self.threads = pattern, threads
        self._arrays = dict(plan_arrays(pattern.height, pattern.width, leaf_size))  # what the C plan points into
        a = self._arrays
        split, top = (int(v) for v in a["split_top"])
        self._stack_size, self._n_weights = int(a["stack_size"]), int(a["n_weights"])
        self._plan = _Plan(n_fronts=a["sep"].size, split=split, top=top, n_owned_b=a["owned_b"].size,
                           n_shared_b=a["shared_b"].size, factor_ptr=_pointer(a["factor_ptr"], _LONG_P))
        for name, _ in _Plan._fields_:
            if name in a and name != "factor_ptr":
                setattr(self._plan, name, _pointer(a[name], _INT_P))
        self._factor = np.empty(int(a["factor_ptr"][-1]))
        self._scratch = np.empty(pattern.height * pattern.width)  # the attenuated image, for edge_weights
        self._workspaces = [self._workspace(k, int(np.diff(a["vars_ptr"]).max()), pattern.n_unknowns)
                            for k in range(threads)]
        self._factorised = False

    def _workspace(self, k: int, max_size: int, n: int) -> _Workspace:
        """Thread k's buffers (kept alive in self._arrays); thread 1 also holds the solve's copy of x."""
        solve_copy = k == 1
        buffers = {
            "trailing": np.empty(max(int(self._arrays["bnd"].max()), 1) ** 2), "stack": np.empty(self._stack_size),
            "work": np.empty(max_size), "x": np.empty(n if solve_copy else 1),
            "saved": np.empty(max(self._arrays["shared_b"].size, 1) if solve_copy else 1),
            "stack_offsets": np.empty(len(self._arrays["sep"]) + 1, dtype=np.int64),
        }
        fronts = np.empty(len(self._arrays["sep"]) + 1, dtype=np.int32)
        for name, array in [*buffers.items(), ("stack_fronts", fronts)]:
            self._arrays[f"ws{k}_{name}"] = array
        ws = _Workspace(top=0, depth=0, stack_offsets=_pointer(buffers.pop("stack_offsets"), _LONG_P),
                        stack_fronts=_pointer(fronts, _INT_P))
        for name, array in buffers.items():
            setattr(ws, name, _pointer(array, _DOUBLE_P))
        return ws

    def _workspace_pair(self) -> tuple[object, object]:
        """The two workspace arguments of the kernel (the second is unused with one thread)."""
        return ctypes.byref(self._workspaces[0]), ctypes.byref(self._workspaces[-1])

    def edge_weights(self, image: np.ndarray, alpha: float, beta: float, gamma: float) -> np.ndarray:
        """The edge weights of an image, computed by the kernel on this solver's threads.

        The same as ``lattice.edge_weight_buffer(image.attenuated_image(image, alpha), beta, gamma)``.

        Args:
            image: a checked float64 image of the pattern's shape (H, W).
            alpha: depth attenuation coefficient (>= 0).
            beta: random-walk edge weight coefficient (> 0).
            gamma: horizontal / diagonal edge penalty (>= 0).

        Returns:
            The flat edge weight buffer (the four families back to back).

        Raises:
            ValueError: the image is not of the pattern's shape.
            RuntimeError: the second edge-weight thread could not start.
        """
        img = np.ascontiguousarray(image, dtype=np.float64)
        if img.shape != (self.pattern.height, self.pattern.width):
            raise ValueError(f"expected a {self.pattern.height} x {self.pattern.width} image, got {img.shape}")
        out = np.empty(self._n_weights)
        if self._lib.gc_edge_weights(img.shape[0], img.shape[1], img, attenuation_profile(img.shape[0], float(alpha)),
                                     beta, gamma, EPS, WEIGHT_FLOOR, self._scratch, out, self.threads) != 0:
            raise RuntimeError("could not start the second edge-weight thread")
        return out

    def factorise(self, weights: np.ndarray) -> None:
        """Numeric Cholesky factorisation of A for new edge weights (lattice.edge_weight_buffer)."""
        flat = np.ascontiguousarray(weights, dtype=np.float64)
        if flat.shape != (self._n_weights,):
            raise ValueError(f"expected {self._n_weights} edge weights, got shape {flat.shape}")
        self._factorised = False
        with _blas_controller().limit(limits=1, user_api="blas"):  # restored on exit
            status = self._lib.gc_factorise(ctypes.byref(self._plan), flat, self._factor, *self._workspace_pair(),
                                            self.threads)
        if status == 1:
            raise RuntimeError("could not start the second factorisation thread")
        if status != 0:
            raise ValueError(f"confidence-map matrix is not positive definite (front {-status - 1})")
        self._factorised = True

    def apply_inverse(self, rhs: np.ndarray) -> np.ndarray:
        """x = A^-1 rhs with the current factor (float64, n_unknowns)."""
        if not self._factorised:
            raise RuntimeError("factorise() must succeed before apply_inverse()")
        x = np.array(rhs, dtype=np.float64, copy=True).ravel()
        if x.size != self.pattern.n_unknowns:
            raise ValueError(f"expected a right-hand side of {self.pattern.n_unknowns} values, got {x.size}")
        with _blas_controller().limit(limits=1, user_api="blas"):
            status = self._lib.gc_solve(ctypes.byref(self._plan), self._factor, x, x.size, *self._workspace_pair(),
                                        self.threads)
        if status != 0:
            raise RuntimeError("could not start the second solve thread")
        return x

    def solve(self, weights: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Refactorise for new edge weights and return x = A^-1 rhs.

        Args:
            weights: the flat edge weight buffer (`lattice.edge_weight_buffer`).
            rhs: the right-hand side b (n_unknowns,).

        Returns:
            x (n_unknowns,), float64.
        """
        self.factorise(weights)
        return self.apply_inverse(rhs)
