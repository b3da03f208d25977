"""usscan evaluate --jobs: the job count, the domains, the job files, and the parent that runs child
processes, hands out the trials and collects them (no ROS: the children here are small Python scripts)."""
from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

import pytest

from usscan.scan.jobs import Job, job_count, job_domains, read_job_file, run_jobs, write_job_file

# a child that takes plan indices from stdin until EOF, "scans" each for SECONDS, writes it to its job
# file; with a LIMIT it exits with code 3 when given a trial beyond that many (a graph that failed)
CHILD = """
import json, os, sys, time
path, seconds, limit = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
entries = []
for line in sys.stdin:
    if limit and len(entries) == limit:
        sys.exit(3)
    time.sleep(seconds)
    k = int(line)
    entries.append({"plan_index": k, "trial": {"n": k, "domain": os.environ["ROS_DOMAIN_ID"]}, "series_file": ""})
    open(path + ".tmp", "w").write(json.dumps({"entries": entries, "settings": {"hard_limit_n": 20.0}}))
    os.replace(path + ".tmp", path)
"""

# a child that writes its first trial, then waits for SIGINT and writes a second one on its way out
SLOW_CHILD = """
import json, os, sys, time
path = sys.argv[1]
def write(entries):
    open(path + ".tmp", "w").write(json.dumps({"entries": entries, "settings": {}}))
    os.replace(path + ".tmp", path)
first = int(sys.stdin.readline())
write([{"plan_index": first, "trial": {}, "series_file": ""}])
try:
    time.sleep(60)
except KeyboardInterrupt:
    write([{"plan_index": first, "trial": {}, "series_file": ""}, {"plan_index": 7, "trial": {}, "series_file": ""}])
    sys.exit(130)
"""


def child(tmp_path, k: int, seconds: float, limit: int = 0) -> Job:
    path = tmp_path / f"job{k}.json"
    return Job([sys.executable, "-c", CHILD, str(path), str(seconds), str(limit)],
               {**os.environ, "ROS_DOMAIN_ID": str(40 + k)}, path, tmp_path / f"job{k}.log")


def test_job_count_defaults_to_one_per_cpu_and_never_exceeds_the_trials():
    assert job_count(0, 72, cpus=2) == 2
    assert job_count(3, 72, cpus=2) == 3  # asked for
    assert job_count(4, 3) == 3 and job_count(0, 1, cpus=8) == 1 and job_count(1, 0) == 1
    assert job_count(0, 100, cpus=64) == 8  # each graph holds about 1.3 GB
    with pytest.raises(ValueError, match="--jobs"):
        job_count(-1, 4)


def test_each_job_has_a_domain_of_its_own():
    assert job_domains(3, 0) == [0, 1, 2]
    assert job_domains(2, 232) == [232, 0]  # wraps within the valid ids
    with pytest.raises(ValueError):
        job_domains(300, 0)


def test_a_job_file_reads_back_and_is_empty_before_the_first_trial(tmp_path):
    path = tmp_path / "job0.json"
    assert read_job_file(path) == {"entries": [], "settings": {}}
    write_job_file(path, [{"plan_index": 3, "trial": {"success": True}, "series_file": "x.json"}], {"a": 1})
    assert read_job_file(path)["entries"][0]["plan_index"] == 3 and not list(tmp_path.glob("*.tmp"))


def test_the_free_job_takes_the_next_trial_and_every_trial_runs_once(tmp_path):
    jobs = [child(tmp_path, 0, 0.02), child(tmp_path, 1, 0.4)]
    (tmp_path / "job0.json").write_text("stale from an earlier run")  # removed before the job starts
    got: list[tuple[int, str]] = []
    codes = run_jobs(jobs, 12, lambda entry, settings: got.append((entry["plan_index"], entry["trial"]["domain"])),
                     poll_s=0.02)
    assert codes == [0, 0]
    assert sorted(k for k, _ in got) == list(range(12))  # each once
    fast = [k for k, domain in got if domain == "40"]
    assert len(fast) > 6 and fast == sorted(fast)  # the quick job took most, each the next in plan order
    assert jobs[0].given + jobs[1].given == 12


def test_a_job_that_fails_leaves_the_rest_to_the_others(tmp_path):
    jobs = [child(tmp_path, 0, 0.05), child(tmp_path, 1, 0.01, limit=2)]  # job 1 fails at its third trial
    got: list[int] = []
    codes = run_jobs(jobs, 10, lambda entry, settings: got.append(entry["plan_index"]), poll_s=0.02)
    assert codes[0] == 0 and codes[1] == 3
    assert len(got) == 9 and len(set(got)) == 9  # only the trial job 1 had when it failed is missing


def test_a_ctrl_c_reaches_the_jobs_and_their_last_trials_are_collected(tmp_path):
    job = Job([sys.executable, "-c", SLOW_CHILD, str(tmp_path / "job0.json")], dict(os.environ),
              tmp_path / "job0.json", tmp_path / "job0.log")
    got: list[int] = []
    main = threading.get_ident()

    def interrupt_when_running() -> None:  # the Ctrl-C comes once the child has written its first trial
        deadline = time.monotonic() + 30
        while not read_job_file(job.job_file)["entries"] and time.monotonic() < deadline:
            time.sleep(0.02)
        signal.pthread_kill(main, signal.SIGINT)

    threading.Thread(target=interrupt_when_running, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        run_jobs([job], 4, lambda entry, settings: got.append(entry["plan_index"]), poll_s=0.02)
    assert job.process.returncode == 130 and sorted(got) == [0, 7]
    assert json.loads(job.job_file.read_text())["entries"][-1]["plan_index"] == 7
