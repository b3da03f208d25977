"""Network namespaces: which one a process is in, and whether it is a private (loopback-only) one.

Every process that opens a ROS context runs in a private network namespace (``scripts/isolated``,
which wraps ``unshare -n``). The test for "private" is the kernel's per-namespace interface list
``/proc/self/net/dev`` holding only ``lo``, the same test ``scripts/isolated`` makes
(``/sys/class/net`` is no use: sysfs is not remounted by ``unshare -n`` and still lists the host's
interfaces).
"""
from __future__ import annotations

import os
from pathlib import Path


def current_netns() -> int:
    """Inode of this process's network namespace."""
    return os.stat("/proc/self/ns/net").st_ino


def netns_of(pid: int) -> int | None:
    """Inode of the network namespace of process ``pid``; None if it is gone or not ours to see."""
    try:
        return os.stat(f"/proc/{pid}/ns/net").st_ino
    except OSError:
        return None


def interfaces(dev_table: str | None = None) -> list[str]:
    """Names of the network interfaces of this namespace (from ``/proc/self/net/dev``)."""
    if dev_table is None:
        dev_table = Path("/proc/self/net/dev").read_text()
    return [line.split(":", 1)[0].strip() for line in dev_table.splitlines()[2:] if ":" in line]


def in_private_netns() -> bool:
    """True inside a network namespace whose only interface is loopback."""
    return interfaces() == ["lo"]


def workspace_root() -> Path:
    """The checkout: ``$US_SCAN_ROOT`` (set by scripts/env.sh), else the one this package lives in."""
    configured = os.environ.get("US_SCAN_ROOT")
    return Path(configured) if configured else Path(__file__).resolve().parents[3]


def isolated_script() -> Path:
    """``scripts/isolated`` of the checkout.

    Raises:
        FileNotFoundError: the checkout has none (set US_SCAN_ROOT).
    """
    path = workspace_root() / "scripts" / "isolated"
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FileNotFoundError(f"{path} not found: set US_SCAN_ROOT to the checkout (source scripts/env.sh)")
    return path
