"""The Fast DDS transport profile a recorded graph runs with: shared memory sized for a stalled reader.

Why (measured, docs/demonstrations.md "Recording"): Fast DDS sends samples between processes of one
host through shared memory. Each participant writes what it publishes into a segment of its own
(default 512 KiB) and pushes a descriptor into the port of every reader's participant. A buffer is
freed once every reader has taken it out of its port; when the segment is full, the writer reuses
the oldest buffers still waiting in a port, and that reader drops those samples on taking them.
The sim's segment held 7 of its 64 KiB images, so a recorder whose receive thread stalled for
50-400 ms on a loaded machine lost, at once, the sim's images, wrenches, poses and joint states of
that moment (the reliable ones too: the repair, a resend from the publisher's 10 kept samples, did
not bring them back). `FASTDDS_PROFILE` (``fastdds_recording.xml``) gives every participant a
16 MiB segment (about 4 s of the sim's output) and a port queue of 8192 descriptors (default 512;
the recorder takes in about 1400 samples a second). The segment is the publisher's: the profile
has to reach the publishing processes, not only the recorder.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

#: the profile file (a Fast DDS XML profile whose default participant profile sets the transports)
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_recording.xml")
#: the variables Fast DDS reads a default profile file from (2.x, 3.x)
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def with_recording_transport(env: Mapping[str, str]) -> dict[str, str]:
    """A copy of ``env`` in which the node processes use `FASTDDS_PROFILE`.

    A profile file the environment names already (either of `PROFILE_VARIABLES`) is kept: a user
    who configures Fast DDS has to size its shared memory themselves.

    Args:
        env: the environment to start the graph's nodes with.

    Returns:
        The environment, with ``FASTRTPS_DEFAULT_PROFILES_FILE`` set unless a profile was named.
    """
    out = dict(env)
    if not any(out.get(name) for name in PROFILE_VARIABLES):
        out[PROFILE_VARIABLES[0]] = str(FASTDDS_PROFILE)
    return out
