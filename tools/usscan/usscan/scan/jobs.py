"""Several scan graphs at once for ``usscan evaluate --jobs N`` (ROS-free: processes and files).

One scan graph keeps this machine's two cores about 80 % busy: its lockstep is a chain (the sim
waits for the controller, the next image for the navigator), so a core idles while the other
answers. N graphs run side by side, each in a child ``usscan evaluate`` on a ROS domain of its own
(``ROS_DOMAIN_ID`` = base + k: no topic, service or discovery traffic crosses between them). The
parent hands out the plan's trials in order, the next one to whichever child has finished its last
(one plan index per line on the child's stdin; EOF: no more), so the jobs end within about one
trial of each other. Each graph runs in the sim's lockstep and a trial does not depend on the
trials before it on its graph, so the trials are the same on any number of jobs: only the wall
time changes.

A job writes its trials to a job file (`write_job_file`, atomically after each trial) that the
parent reads while the jobs run, for the hand-out, its progress bar and results.json in plan order.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

MAX_DOMAIN_ID = 232  # the largest ROS domain id of the default port mapping (7400 + 250 d + ...)
POLL_S = 0.2  # how often the parent reads the job files (wall s): a job waits this long at most for its next trial
AUTO_MAX_JOBS = 8  # --jobs 0 takes one per CPU up to this many (each graph holds about 1.3 GB)
STOP_WAIT_S = 120.0  # after a Ctrl-C, how long a job may take to write its trials and stop its graph


def job_count(requested: int, trials: int, cpus: int | None = None) -> int:
    """How many graphs to run: ``requested``, or with 0 one per CPU this process may use (at most
    `AUTO_MAX_JOBS`); never more than there are trials, at least 1.

    Raises:
        ValueError: ``requested`` < 0.
    """
    if requested < 0:
        raise ValueError(f"--jobs must be >= 0 (0: one per CPU), got {requested}")
    if requested == 0:
        requested = min(AUTO_MAX_JOBS, cpus if cpus is not None else len(os.sched_getaffinity(0)))
    return max(1, min(requested, trials))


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
    """One child ``usscan evaluate`` (reading its trials' plan indices from stdin) and where it reports."""

    command: list[str]
    env: dict[str, str]
    job_file: Path
    log_file: Path
    process: subprocess.Popen | None = None
    given: int = 0  # trials handed to it
    done: int = 0  # trials it has written


def run_jobs(jobs: Sequence[Job], trials: int, on_entry: Callable[[dict, dict], None],
             poll_s: float = POLL_S) -> list[int]:
    """Start every job, hand out the plan indices 0 .. ``trials`` - 1 in order, each to a job that has
    written all it was given, pass each new trial to ``on_entry(entry, job settings)`` as its job
    writes it, and return the jobs' exit codes once all have ended.

    A job that exits early gets no more trials (the others take the rest; the trial it had is not
    written). A Ctrl-C (or `usscan.cli.Terminated`) is passed on to the jobs as SIGINT: each writes
    the trials it has and stops its graph; their trials are collected, then the interrupt is raised
    again.
    """
    pending = deque(range(trials))

    def collect() -> None:
        for job in jobs:
            doc = read_job_file(job.job_file)
            for entry in doc["entries"][job.done:]:
                on_entry(entry, doc["settings"])
            job.done = max(job.done, len(doc["entries"]))

    def hand_out() -> None:
        for job in jobs:
            stdin = job.process.stdin
            if stdin.closed or job.done < job.given:
                continue
            try:
                if pending and job.process.poll() is None:
                    stdin.write(f"{pending.popleft()}\n")
                    stdin.flush()
                    job.given += 1
                else:
                    stdin.close()  # no more: the job stops its graph and exits
            except OSError:  # a broken pipe: the job is gone, the others take the rest
                with contextlib.suppress(OSError):
                    stdin.close()

    try:
        for job in jobs:
            job.job_file.unlink(missing_ok=True)
            with open(job.log_file, "ab") as log:
                job.process = subprocess.Popen(job.command, env=job.env, stdin=subprocess.PIPE, stdout=log,
                                               stderr=subprocess.STDOUT, text=True)
        hand_out()
        while any(job.process.poll() is None for job in jobs):
            time.sleep(poll_s)
            collect()
            hand_out()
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
