"""The fast mode's solvers: the lattice multifrontal Cholesky (C kernel) against CHOLMOD, and the pool."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from us_perception import ConfidenceMapPool, ConfidenceMapper, confidence_map
from us_perception.confidence import grid_cholesky
from us_perception.confidence.grid_cholesky import GridCholesky, KernelUnavailable, kernel_available
from us_perception.confidence.image import attenuated_image
from us_perception.confidence.lattice import edge_weight_buffer, lattice_pattern, split_families
from us_perception.confidence.solver import LaplacianSolver
from us_perception.synthetic_bmode import StreamSpec, bmode_stream

pytestmark = pytest.mark.skipif(not kernel_available(), reason="no C compiler for the grid Cholesky kernel")


def _system(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edge weights for GridCholesky, CSC values for CHOLMOD, right-hand side) of an image."""
    weights = edge_weight_buffer(attenuated_image(image.astype(np.float64), 2.0), 90.0, 0.05)
    values, rhs = lattice_pattern(*image.shape).values(split_families(weights, *image.shape))
    return weights, values, rhs


@pytest.mark.parametrize("shape", [(3, 1), (3, 6), (4, 1), (7, 4), (40, 33), (61, 128), (130, 97)])
def test_grid_cholesky_equals_cholmod_on_speckle(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    image = rng.random(shape) * 255.0
    weights, values, rhs = _system(image)
    pattern = lattice_pattern(*shape)
    ours = GridCholesky(pattern).solve(weights, rhs)
    reference = LaplacianSolver(pattern).solve(values, rhs)
    assert np.abs(ours - reference).max() <= 1e-9


@pytest.mark.parametrize("leaf_size", [1, 4, 64])
def test_grid_cholesky_is_exact_for_any_leaf_size(leaf_size: int) -> None:
    frame = next(iter(bmode_stream(1, StreamSpec(height=64, width=72, seed=4))))
    weights, values, rhs = _system(frame)
    pattern = lattice_pattern(64, 72)
    ours = GridCholesky(pattern, leaf_size=leaf_size).solve(weights, rhs)
    assert np.abs(ours - LaplacianSolver(pattern).solve(values, rhs)).max() <= 1e-9


@pytest.mark.parametrize("shape", [(3, 1), (3, 6), (9, 8), (40, 33), (64, 200), (201, 64)])
def test_two_threads_give_the_one_thread_solution(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(shape[0] + 7 * shape[1])
    weights, _, rhs = _system(rng.random(shape) * 255.0)
    pattern = lattice_pattern(*shape)
    one, two = GridCholesky(pattern), GridCholesky(pattern, threads=2)
    for _ in range(2):  # the workspaces are reused frame after frame
        assert np.abs(two.solve(weights, rhs) - one.solve(weights, rhs)).max() <= 1e-13
    with pytest.raises(ValueError):
        GridCholesky(pattern, threads=3)


# The kernel's edge weights against numpy's: the same formula, but exp() is the C library's (glibc:
# < 1 ULP) in the kernel and numpy's own SIMD exp (AVX-512F, AVX2 or scalar builds, each within
# ~3 ULP) in lattice.py, and a compiler may contract a * b + c into an FMA. Bit equality between
# two implementations is not a property any compiler or libm promises; a few ULP is what two
# faithful exp()s can differ by. 8 ULP (1.8e-15 relative) leaves room for both plus the final
# rounding of "+ floor", and is still 10^8 times tighter than the 1e-3 the map has to meet.
WEIGHT_MAX_ULP = 8


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("shape", [(3, 1), (4, 1), (3, 6), (9, 8), (101, 37), (256, 256)])
def test_kernel_edge_weights_are_the_numpy_ones_to_a_few_ulp(shape: tuple[int, int], threads: int) -> None:
    rng = np.random.default_rng(shape[0] * 31 + shape[1])
    solver = GridCholesky(lattice_pattern(*shape), threads=threads)
    for image in (rng.random(shape) * 255.0, np.full(shape, 7.0)):  # speckle, and a flat image (ptp = 0)
        expected = edge_weight_buffer(attenuated_image(image, 1.5), 60.0, 0.1)
        got = solver.edge_weights(image, 1.5, 60.0, 0.1)
        assert got.shape == expected.shape
        np.testing.assert_array_max_ulp(got, expected, maxulp=WEIGHT_MAX_ULP)
    with pytest.raises(ValueError):
        solver.edge_weights(np.zeros((shape[0] + 1, shape[1])), 2.0, 90.0, 0.05)


def test_grid_cholesky_refactorises_frame_after_frame() -> None:
    pattern = lattice_pattern(96, 96)
    solver = GridCholesky(pattern)
    for frame in bmode_stream(4, StreamSpec(height=96, width=96, seed=8)):
        weights, values, rhs = _system(frame)
        assert np.abs(solver.solve(weights, rhs) - LaplacianSolver(pattern).solve(values, rhs)).max() <= 1e-9


def test_grid_cholesky_rejects_bad_input_and_keeps_no_stale_factor() -> None:
    pattern = lattice_pattern(12, 10)
    solver = GridCholesky(pattern)
    weights, _, rhs = _system(np.arange(120.0).reshape(12, 10))
    with pytest.raises(RuntimeError):
        solver.apply_inverse(rhs)  # nothing factorised yet
    with pytest.raises(ValueError):
        solver.factorise(weights[:-1])
    solver.factorise(weights)
    with pytest.raises(ValueError):
        solver.apply_inverse(rhs[:-3])
    with pytest.raises(ValueError, match="not positive definite"):
        solver.factorise(-weights)  # negative weights: a negative diagonal
    with pytest.raises(RuntimeError):
        solver.apply_inverse(rhs)  # the failed factorisation does not leave the old factor usable


def test_kernel_build_reports_a_missing_compiler(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.raises(KernelUnavailable, match="no C compiler"):
        grid_cholesky._compile(tmp_path / "kernel.so")
    assert not list(tmp_path.glob("*.so"))


def test_cached_kernel_is_keyed_by_compiler_machine_and_target_isa(tmp_path) -> None:
    key = grid_cholesky.kernel_build_key()
    assert set(key) >= {"source_sha256", "flags", "compiler", "compiler_version", "machine", "target_isa"}
    assert key["compiler_version"] and key["machine"]
    assert "-march=native" not in key["flags"]  # a portable baseline: the cache may be shared between CPUs
    _, path = grid_cholesky.load_kernel(tmp_path)
    record = json.loads(path.with_suffix(".json").read_text())
    assert record == key
    flags = grid_cholesky.cpu_flags()
    if flags is not None:
        assert set(key["target_isa"]) <= flags  # the binary needs nothing this CPU lacks
    assert grid_cholesky.load_kernel(tmp_path)[1] == path  # the same key: the cached binary is reused


def test_a_kernel_built_for_another_cpu_or_compiler_is_never_loaded(tmp_path, monkeypatch) -> None:
    real_key = grid_cholesky.kernel_build_key
    _, native_path = grid_cholesky.load_kernel(tmp_path)
    # Another CPU (AVX-512 targeted) with the same compiler: another file name, this one untouched.
    foreign = dict(real_key(), target_isa=["avx", "avx2", "avx512f", "fma"])
    monkeypatch.setattr(grid_cholesky, "kernel_build_key", lambda: foreign)
    monkeypatch.setattr(grid_cholesky, "cpu_flags", lambda: frozenset({"sse", "sse2"}))  # ... which we lack
    before = native_path.stat().st_mtime_ns
    with pytest.raises(KernelUnavailable, match="lacks"):
        grid_cholesky.load_kernel(tmp_path)
    assert native_path.stat().st_mtime_ns == before
    # A binary whose record names another compiler version (a shared cache, a copied file) is rebuilt.
    monkeypatch.setattr(grid_cholesky, "kernel_build_key", real_key)
    monkeypatch.setattr(grid_cholesky, "cpu_flags", lambda: None)
    record = native_path.with_suffix(".json")
    stale = dict(json.loads(record.read_text()), compiler_version="gcc 4.8 (another machine)")
    record.write_text(json.dumps(stale))
    native_path.unlink()  # (a new file: this process still maps the old one)
    native_path.write_bytes(b"not a shared library")  # what a foreign binary could be: never loaded
    lib, path = grid_cholesky.load_kernel(tmp_path)
    assert path == native_path and json.loads(record.read_text()) == real_key()
    assert native_path.read_bytes()[:4] == b"\x7fELF"  # rebuilt here
    assert hasattr(lib, "gc_factorise")


def test_kernel_blas_calls_use_one_blas_thread_and_restore_the_callers_setting() -> None:
    from threadpoolctl import threadpool_info, threadpool_limits

    pattern = lattice_pattern(40, 33)
    weights, _, rhs = _system(np.random.default_rng(1).random((40, 33)) * 255.0)
    solver = GridCholesky(pattern, threads=2)
    seen: list[int] = []
    original = solver._lib.gc_factorise

    def spy(*args):
        seen.extend(info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas")
        return original(*args)

    solver._lib = type("Spy", (), {"gc_factorise": staticmethod(spy), "gc_solve": solver._lib.gc_solve})()
    with threadpool_limits(limits=2, user_api="blas"):  # a caller that wants threaded BLAS for its own work
        before = [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]
        solver.solve(weights, rhs)
        after = [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]
    assert 2 in before or os.cpu_count() == 1  # there is something to limit
    assert seen and set(seen) == {1}
    assert after == before


def test_kernel_builds_into_the_cache_directory(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("US_PERCEPTION_CACHE", str(tmp_path / "cache"))
    target = grid_cholesky.cache_dir() / "kernel.so"
    grid_cholesky._compile(target)
    assert target.is_file() and [p.name for p in target.parent.iterdir()] == ["kernel.so"]  # no temp file left


def test_mapper_solvers_give_the_same_map_and_bad_names_are_refused() -> None:
    frames = list(bmode_stream(3, StreamSpec(height=80, width=64, seed=5)))
    grid, cholmod = ConfidenceMapper(solver="grid"), ConfidenceMapper(solver="cholmod")
    threaded = ConfidenceMapper(threads=2)
    assert (grid.solver, cholmod.solver, ConfidenceMapper().solver) == ("grid", "cholmod", "grid")
    assert ConfidenceMapper().threads == min(2, len(os.sched_getaffinity(0)))  # default: both cores when there are two
    for frame in frames:
        assert np.abs(grid(frame) - cholmod(frame)).max() <= 1e-10
        assert np.abs(grid(frame) - confidence_map(frame)).max() <= 1e-10
        assert np.abs(threaded(frame) - grid(frame)).max() <= 1e-13
    with pytest.raises(ValueError):
        ConfidenceMapper(solver="superlu")
    with pytest.raises(ValueError):
        ConfidenceMapper(threads=0)


def test_pool_maps_a_stream_in_order_exactly_like_one_mapper() -> None:
    frames = list(bmode_stream(7, StreamSpec(height=64, width=64, seed=6)))
    expected = [ConfidenceMapper(threads=1)(frame) for frame in frames]  # the pool's workers run 1 thread each
    with ConfidenceMapPool(workers=2) as pool:
        assert (pool.solver, pool.backend) == ("grid", "thread")
        maps = list(pool.map(frames))
        single = pool(frames[3])
        floats = pool.submit(frames[2].astype(np.float32)).result()
    assert len(maps) == len(frames)
    for got, want in zip(maps, expected):
        assert np.array_equal(got, want)
    assert np.array_equal(single, expected[3])
    assert np.abs(floats - expected[2]).max() <= 1e-10


def test_cholmod_pool_runs_on_processes_and_gives_the_same_maps() -> None:
    frames = list(bmode_stream(4, StreamSpec(height=48, width=40, seed=7)))
    with ConfidenceMapPool(workers=2, solver="cholmod", image_shape=(48, 40)) as pool:
        assert pool.backend == "process"
        maps = list(pool.map(frames))
    for got, frame in zip(maps, frames):
        assert np.abs(got - confidence_map(frame)).max() <= 1e-10


def test_pool_refuses_bad_frames_and_settings_in_the_caller() -> None:
    with pytest.raises(ValueError):
        ConfidenceMapPool(workers=0)
    with pytest.raises(ValueError):
        ConfidenceMapPool(beta=-1.0)
    with pytest.raises(ValueError):
        ConfidenceMapPool(image_shape=(2, 8))
    pool = ConfidenceMapPool(workers=1)
    with pytest.raises(ValueError):
        pool.submit(np.zeros((2, 5)))  # too few rows: refused here, not in a worker
    nan = np.ones((8, 8))
    nan[3, 3] = np.nan
    with pytest.raises(ValueError):
        pool.submit(nan)
    assert pool(np.full((8, 8), 7, np.uint8)).shape == (8, 8)  # still works after refusals
    pool.close()
    with pytest.raises(RuntimeError, match="closed"):
        pool.submit(np.zeros((8, 8)))


def test_without_the_kernel_auto_falls_back_to_cholmod_and_grid_is_refused(monkeypatch) -> None:
    from us_perception.confidence import mapper as mapper_module

    monkeypatch.setattr(mapper_module, "kernel_available", lambda: False)
    frame = next(iter(bmode_stream(1, StreamSpec(height=40, width=32, seed=2))))
    fallback = ConfidenceMapper()
    assert fallback.solver == "cholmod"
    assert np.abs(fallback(frame) - confidence_map(frame)).max() <= 1e-12
    with pytest.raises(RuntimeError, match="C kernel"):
        ConfidenceMapper(solver="grid")


def test_plans_are_cached_on_disk_and_a_damaged_file_is_rebuilt(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("US_PERCEPTION_CACHE", str(tmp_path))
    grid_cholesky.plan_arrays.cache_clear()
    try:
        built = grid_cholesky.plan_arrays(20, 18)
        files = list((tmp_path / "plans").glob("grid-plan-20x18-*.npz"))
        assert len(files) == 1 and [p.name for p in (tmp_path / "plans").iterdir()] == [files[0].name]
        grid_cholesky.plan_arrays.cache_clear()
        loaded = grid_cholesky.plan_arrays(20, 18)
        assert loaded.keys() == built.keys() and all(np.array_equal(loaded[k], built[k]) for k in built)
        assert not loaded["vars"].flags.writeable
        files[0].write_bytes(b"not a zip file")
        grid_cholesky.plan_arrays.cache_clear()
        rebuilt = grid_cholesky.plan_arrays(20, 18)
        assert all(np.array_equal(rebuilt[k], built[k]) for k in built)
        weights, values, rhs = _system(np.random.default_rng(3).random((20, 18)))
        pattern = lattice_pattern(20, 18)
        assert np.abs(GridCholesky(pattern).solve(weights, rhs) - LaplacianSolver(pattern).solve(values, rhs)).max() < 1e-9
    finally:
        grid_cholesky.plan_arrays.cache_clear()
