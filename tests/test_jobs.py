"""usscan evaluate --jobs: the split of the plan, the domains, the job files, and the parent that runs
child processes and collects their trials (no ROS: the children here are small Python scripts)."""
from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

import pytest

from usscan.scan.jobs import Job, job_count, job_domains, read_job_file, run_jobs, split_plan, write_job_file

# a child that writes one entry per plan index to its job file, then exits with the given code
CHILD = """
import json, os, sys, time
path, code, indices = sys.argv[1], int(sys.argv[2]), [int(v) for v in sys.argv[3].split(",")]
entries = []
for k in indices:
    time.sleep(0.05)
    entries.append({"plan_index": k, "trial": {"n": k, "domain": os.environ["ROS_DOMAIN_ID"]}, "series_file": ""})
    tmp = path + ".tmp"
    open(tmp, "w").write(json.dumps({"entries": entries, "settings": {"hard_limit_n": 20.0}}))
    os.replace(tmp, path)
sys.exit(code)
"""

# a child that writes one entry, then waits for SIGINT and writes a second one on its way out
SLOW_CHILD = """
import json, os, sys, time
path = sys.argv[1]
def write(entries):
    open(path + ".tmp", "w").write(json.dumps({"entries": entries, "settings": {}}))
    os.replace(path + ".tmp", path)
write([{"plan_index": 0, "trial": {}, "series_file": ""}])
try:
    time.sleep(60)
except KeyboardInterrupt:
    write([{"plan_index": 0, "trial": {}, "series_file": ""}, {"plan_index": 2, "trial": {}, "series_file": ""}])
    sys.exit(130)
"""


def test_job_count_defaults_to_one_per_cpu_and_never_exceeds_the_trials():
    assert job_count(0, 72, cpus=2) == 2
    assert job_count(3, 72, cpus=2) == 3  # asked for
    assert job_count(4, 3) == 3 and job_count(0, 1, cpus=8) == 1 and job_count(1, 0) == 1
    with pytest.raises(ValueError, match="--jobs"):
        job_count(-1, 4)


def test_every_trial_goes_to_exactly_one_job_in_plan_order():
    parts = split_plan(7, 3)
    assert parts == [[0, 3, 6], [1, 4], [2, 5]]
    assert sorted(k for p in parts for k in p) == list(range(7))
    assert split_plan(2, 3)[2] == []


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


def test_run_jobs_collects_every_trial_once_and_reports_the_exit_codes(tmp_path):
    jobs = [Job([sys.executable, "-c", CHILD, str(tmp_path / f"job{k}.json"), str(code), indices],
                {**os.environ, "ROS_DOMAIN_ID": str(40 + k)}, tmp_path / f"job{k}.json", tmp_path / f"job{k}.log")
            for k, (code, indices) in enumerate([(0, "0,2,4"), (3, "1,3")])]
    (tmp_path / "job0.json").write_text("stale from an earlier run")  # removed before the job starts
    got: list[tuple[int, str]] = []
    codes = run_jobs(jobs, lambda entry, settings: got.append((entry["plan_index"], entry["trial"]["domain"])),
                     poll_s=0.02)
    assert codes == [0, 3]
    assert sorted(got) == [(0, "40"), (1, "41"), (2, "40"), (3, "41"), (4, "40")]  # each once, from its job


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
        run_jobs([job], lambda entry, settings: got.append(entry["plan_index"]), poll_s=0.02)
    assert job.process.returncode == 130 and sorted(got) == [0, 2]
    assert json.loads(job.job_file.read_text())["entries"][-1]["plan_index"] == 2
