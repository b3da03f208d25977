"""Several scan graphs at once for ``usscan evaluate --jobs N`` (ROS-free: processes and files).

One scan graph keeps this machine's two cores about 80 % busy: its lockstep is a chain (the sim
waits for the controller, the next image for the navigator), so a core idles while the other
answers. N graphs run side by side, each in a child ``usscan evaluate`` on a ROS domain of its own
(``ROS_DOMAIN_ID`` = base + k: no topic, service or discovery traffic crosses between them), each on
every N-th trial of the plan. Each graph runs in the sim's lockstep, so its trials are the same
whatever the others do to its speed: only the wall time changes.

A job writes its trials to a job file (`write_job_file`, atomically after each trial) that the
parent reads while the jobs run, for its progress bar and for results.json in plan order.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

MAX_DOMAIN_ID = 232  # the largest ROS domain id of the default port mapping (7400 + 250 d + ...)
POLL_S = 0.5  # how often the parent reads the job files (wall s)
STOP_WAIT_S = 120.0  # after a Ctrl-C, how long a job may take to write its trials and stop its graph


def job_count(requested: int, trials: int, cpus: int | None = None) -> int:
    """How many graphs to run: ``requested``, or with 0 one per CPU this process may use; never more
    than there are trials, at least 1.

    Raises:
        ValueError: ``requested`` < 0.
    """
    if requested < 0:
        raise ValueError(f"--jobs must be >= 0 (0: one per CPU), got {requested}")
    if requested == 0:
        requested = cpus if cpus is not None else len(os.sched_getaffinity(0))
    return max(1, min(requested, trials))


def split_plan(trials: int, jobs: int) -> list[list[int]]:
    """The plan indices of each job: every ``jobs``-th trial (job k: k, k + jobs, ...)."""
    return [list(range(k, trials, jobs)) for k in range(jobs)]


def job_domains(jobs: int, base: int) -> list[int]:
    """The ROS domain id of each job: ``base``, ``base`` + 1, ... (wrapping within 0..MAX_DOMAIN_ID).

    Raises:
        ValueError: more jobs than domain ids.
    """
    if jobs > MAX_DOMAIN_ID + 1:
        raise ValueError(f"{jobs} jobs need more than the {MAX_DOMAIN_ID + 1} ROS domain ids")
    return [(base + k) % (MAX_DOMAIN_ID + 1) for k in range(jobs)]


def write_job_file(path: Path, entries: list[dict], settings: dict) -> None:
    """The job's trials so far (``entries``: {"plan_index", "trial", "series_file"}), written atomically."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"entries": entries, "settings": settings}) + "\n")
    os.replace(tmp, path)


def read_job_file(path: Path) -> dict:
    """A job file's content ({"entries": [], "settings": {}} while the job has written none)."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return {"entries": [], "settings": {}}


@dataclass
class Job:
    """One child ``usscan evaluate`` and where it reports."""

    command: list[str]
    env: dict[str, str]
    job_file: Path
    log_file: Path
    process: subprocess.Popen | None = None


def run_jobs(jobs: Sequence[Job], on_entry: Callable[[dict, dict], None], poll_s: float = POLL_S) -> list[int]:
    """Start every job, hand each new trial to ``on_entry(entry, job settings)`` as its job writes it,
    and return the jobs' exit codes once all have ended.

    A Ctrl-C (or `usscan.cli.Terminated`) is passed on to the jobs as SIGINT: each writes the trials
    it has and stops its graph; their trials are collected, then the interrupt is raised again.
    """
    seen: set[tuple[int, int]] = set()

    def collect() -> None:
        for k, job in enumerate(jobs):
            doc = read_job_file(job.job_file)
            for entry in doc["entries"]:
                key = (k, int(entry["plan_index"]))
                if key not in seen:
                    seen.add(key)
                    on_entry(entry, doc["settings"])

    try:
        for job in jobs:
            job.job_file.unlink(missing_ok=True)
            with open(job.log_file, "ab") as log:
                job.process = subprocess.Popen(job.command, env=job.env, stdin=subprocess.DEVNULL, stdout=log,
                                               stderr=subprocess.STDOUT)
        while any(job.process.poll() is None for job in jobs):
            time.sleep(poll_s)
            collect()
    except KeyboardInterrupt:
        for job in jobs:
            if job.process is not None and job.process.poll() is None:
                job.process.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_WAIT_S
        for job in jobs:
            if job.process is not None:
                try:
                    job.process.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    job.process.terminate()  # `usscan.cli.Terminated`: the same unwinding
                    job.process.wait(STOP_WAIT_S)
        collect()
        raise
    collect()
    return [job.process.returncode for job in jobs]
