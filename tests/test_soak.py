"""The soak run's ROS-free core (`usscan.scan.soak`): RSS from /proc, the soak's sim clock, the growth
statistics on series of known slope, the verdict on a growing and a flat series, the sampler thread,
the figure; and the command's bad input (no graph is started)."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from usscan.scan.soak import (BOUND_MIB, Sampler, SoakClock, SoakSample, growth_table, node_growth, plot_soak,
                              quantiles_ms, rss_mib, samples_from_json, samples_json, slope_per_hour, trend, verdict,
                              warmup_s)


def test_rss_of_this_process_agrees_with_ps():
    mine = rss_mib(os.getpid())
    assert mine is not None and 5.0 < mine < 50_000
    ps = subprocess.run(["ps", "-o", "rss=", "-p", str(os.getpid())], capture_output=True, text=True, check=True)
    assert mine == pytest.approx(int(ps.stdout) / 1024.0, rel=0.2)


def test_rss_grows_when_the_process_touches_memory():
    before = rss_mib(os.getpid())
    block = np.ones(64 * 2**20 // 8)  # 64 MiB, touched
    after = rss_mib(os.getpid())
    assert after - before > 50.0
    del block


def test_rss_of_a_vanished_or_zombie_process_is_none():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    while True:  # a zombie until waited for: /proc/PID/status exists, without VmRSS
        with open(f"/proc/{child.pid}/status") as f:
            if "State:\tZ" in f.read():
                break
        time.sleep(0.01)
    assert rss_mib(child.pid) is None
    child.wait()
    assert rss_mib(child.pid) is None  # gone
    assert rss_mib(2**22 + 12345) is None  # above pid_max


def test_rss_parses_a_status_file_in_kib(tmp_path):
    (tmp_path / "42").mkdir()
    (tmp_path / "42" / "status").write_text("Name:\tsim_node\nVmPeak:\t 999 kB\nVmRSS:\t  204800 kB\nThreads:\t9\n")
    assert rss_mib(42, proc=tmp_path) == 200.0
    (tmp_path / "42" / "status").write_text("Name:\tx\nVmRSS:\t 1 MB\n")
    with pytest.raises(ValueError, match="kB"):
        rss_mib(42, proc=tmp_path)


def series(slope_mib_per_h: float, minutes: float = 30.0, step_s: float = 5.0, start_mib: float = 300.0,
           noise_mib: float = 0.0, seed: int = 0) -> list[SoakSample]:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, minutes * 60.0 + 1e-9, step_s)
    values = start_mib + slope_mib_per_h * t / 3600.0 + noise_mib * rng.standard_normal(t.size)
    return [SoakSample(float(i), float(s), {"sim_node": float(v), "navigator": 120.0}) for i, (s, v) in
            enumerate(zip(t, values))]


def test_the_growth_statistics_find_a_known_slope():
    samples = series(60.0, noise_mib=0.5)
    g = node_growth("sim_node", samples, warmup=300.0)
    assert g.slope_mib_per_h == pytest.approx(60.0, rel=0.03)
    assert g.span_s == pytest.approx(1500.0)
    assert g.fit_growth_mib == pytest.approx(25.0, rel=0.03)
    # windows of 2 min at either end of 5..30 min: means at 6 and 29 min -> 23 MiB apart
    assert g.growth_mib == pytest.approx(23.0, abs=0.5)
    assert g.first_mib == pytest.approx(300.0, abs=2.0) and g.last_mib == pytest.approx(330.0, abs=2.0)
    assert g.samples == len(samples) and g.after_warmup == 301 and g.missing == 0
    flat = node_growth("navigator", samples, warmup=300.0)
    assert flat.slope_mib_per_h == pytest.approx(0.0, abs=1e-9) and flat.growth_mib == 0.0
    assert [row.label for row in growth_table(samples, 300.0)] == ["sim_node", "navigator"]
    assert slope_per_hour(np.array([0.0, 3600.0]), np.array([1.0, 4.0])) == pytest.approx(3.0)
    assert math.isnan(slope_per_hour(np.array([5.0]), np.array([1.0])))


def test_the_warm_up_is_left_out():
    """A steep rise in the first 5 minutes, flat after: no growth after the warm-up."""
    samples = [SoakSample(s.wall_s, s.sim_s, {"sim_node": min(s.sim_s, 300.0) * 0.5 + 100.0}) for s in series(0.0)]
    g = node_growth("sim_node", samples, warmup=warmup_s(1800.0))
    assert g.first_mib == 100.0 and g.peak_mib == 250.0
    assert g.growth_mib == 0.0 and g.slope_mib_per_h == pytest.approx(0.0, abs=1e-9)
    assert verdict([g]).status == "pass"
    assert warmup_s(1800.0) == 300.0 and warmup_s(60.0) == pytest.approx(10.0)


def test_the_verdict_fails_a_growing_series_and_passes_a_flat_noisy_one():
    grown = verdict(growth_table(series(60.0, noise_mib=1.0), warmup_s(1800.0)))
    assert grown.status == "fail" and any("sim_node: grew" in r for r in grown.reasons), grown
    flat = verdict(growth_table(series(0.0, noise_mib=3.0, seed=1), warmup_s(1800.0)))
    assert flat.status == "pass", flat
    just_below = 0.95 * BOUND_MIB / (1500.0 / 3600.0)  # MiB per hour: 95 % of the bound over the 25 min
    assert verdict(growth_table(series(just_below), warmup_s(1800.0))).status == "pass"


def test_one_step_mid_run_fails_by_the_window_means():
    samples = [SoakSample(s.wall_s, s.sim_s, {"confidence_node": 200.0 + (30.0 if s.sim_s > 1000 else 0.0)})
               for s in series(0.0)]
    v = verdict(growth_table(samples, 300.0))
    assert v.status == "fail" and "window means +30.0 MiB" in v.reasons[0], v


def test_a_vanished_process_fails_and_a_short_run_is_inconclusive():
    samples = series(0.0)
    samples[-1].rss_mib["navigator"] = None
    v = verdict(growth_table(samples, 300.0))
    assert v.status == "fail" and "navigator: gone in 1 of" in v.reasons[0]
    short = series(0.0, minutes=2.0)
    v = verdict(growth_table(short, warmup_s(120.0)))
    assert v.status == "inconclusive" and "a verdict needs" in v.reasons[0]
    assert verdict([]).status == "inconclusive"


def test_the_soak_clock_counts_trials_across_placements():
    clock = SoakClock(1000.0, start_raw_s=37.2)  # the start-up ran 37 s on the first placement
    assert clock.now(40.0) == 0.0  # before the first reset: nothing scanned
    assert clock.now(1000.0 + 12.5) == pytest.approx(12.5)  # the first trial's placement
    assert clock.trial_done(1000.0 + 20.25) == pytest.approx(20.25)
    assert clock.done_s == pytest.approx(20.25)
    assert clock.now(1000.0 + 20.5) == pytest.approx(20.25)  # still on the finished placement, between trials
    assert clock.now(2000.0 + 3.0) == pytest.approx(23.25)  # the next placement
    assert clock.trial_done(2000.0 + 10.0) == pytest.approx(10.0) and clock.done_s == pytest.approx(30.25)
    with pytest.raises(ValueError, match="still on the placement"):
        clock.trial_done(2000.0 + 11.0)  # no reset since the last trial
    with pytest.raises(ValueError):
        SoakClock(0.0, 0.0)


def test_the_sampler_samples_on_its_thread():
    sim = [0.0]
    sampler = Sampler(lambda: {"self": os.getpid(), "gone": 2**22 + 12345}, lambda: sim[0], period_s=0.02)
    sampler.start()
    deadline = time.monotonic() + 10.0
    while len(sampler.samples) < 5 and time.monotonic() < deadline:
        sim[0] += 1.0
        time.sleep(0.01)
    sampler.stop()
    samples = sampler.samples
    assert len(samples) >= 6  # the first, >= 4 from the thread, the last
    assert all(s.rss_mib["self"] > 0 and s.rss_mib["gone"] is None for s in samples)
    assert [s.wall_s for s in samples] == sorted(s.wall_s for s in samples)
    assert samples_from_json(samples_json(samples))[1].rss_mib["gone"] is None
    with pytest.raises(ValueError):
        Sampler(dict, float, period_s=0.0)


def trial(number: int, method: str, sim_end_s: float, compute_ms: float) -> dict:
    return {"trial": number, "method": method, "sim_end_s": sim_end_s, "latency_p50_ms": 33.3,
            "latency_p95_ms": 33.4, "compute_p50_ms": compute_ms, "compute_p95_ms": 2 * compute_ms}


def test_quantiles_and_trend():
    assert quantiles_ms([0.01, 0.02, float("nan"), 0.03]) == pytest.approx((20.0, 29.0))
    assert all(math.isnan(q) for q in quantiles_ms([]))
    trials = [trial(i, "servo" if i % 2 else "interval", 60.0 * i, 1.0 + i) for i in range(40)]
    medians = trend(trials, "compute_p50_ms", warmup=300.0, window_s=300.0)
    assert set(medians) == {"interval", "servo"}
    first, last = medians["interval"]
    assert first == pytest.approx(9.0) and last == pytest.approx(37.0)  # trials 6, 8, 10 and 34, 36, 38


def test_the_figure_is_written(tmp_path):
    samples = series(10.0, noise_mib=1.0)
    trials = [trial(i, ("servo", "iprompt", "interval")[i % 3], 40.0 * (i + 1), 0.5 + 0.01 * i) for i in range(45)]
    plot_soak(tmp_path / "soak.png", samples, trials, warmup=300.0)
    data = (tmp_path / "soak.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 30_000


def run_soak(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "US_SCAN_NO_NETNS": "1"}  # it fails before any ROS context
    return subprocess.run([sys.executable, "-m", "usscan", "soak", *args], capture_output=True, text=True,
                          timeout=120, env=env)


def test_bad_input_is_a_clear_error(tmp_path):
    from us_sim_bridge.scenario import generate_scenarios, save_scenarios

    save_scenarios(tmp_path / "scenarios.json", generate_scenarios(2, seed=7001))
    missing = run_soak("--scenarios", str(tmp_path / "none.json"), "--out", str(tmp_path / "out"))
    assert missing.returncode == 2 and "no scenario file" in missing.stderr, missing.stderr
    for minutes in ("0", "-1", "nan"):
        done = run_soak("--scenarios", str(tmp_path / "scenarios.json"), "--sim-minutes", minutes,
                        "--out", str(tmp_path / "out"))
        assert done.returncode == 2 and "--sim-minutes must be > 0" in done.stderr, done.stderr
    no_model = run_soak("--scenarios", str(tmp_path / "scenarios.json"), "--method", "interval",
                        "--models", str(tmp_path), "--out", str(tmp_path / "out"))
    assert no_model.returncode == 2 and "no interval.npz" in no_model.stderr, no_model.stderr
    assert "Traceback" not in missing.stderr + no_model.stderr
    assert not (tmp_path / "out").exists()
