"""A ROS_DOMAIN_ID of its own for a test module or a benchmark, so that parallel runs (and other ROS 2 users of
this machine) never meet: none that another run holds (a lock file per domain in /tmp), none whose port block
has a bound UDP socket (a DDS participant of someone else's). Domains 50–101: Linux keeps their ports below the
ephemeral range (41 is left to experiments by hand)."""

from __future__ import annotations

import fcntl
import random
from pathlib import Path

DOMAINS = [d for d in range(50, 102) if d != 41]


def _udp_ports_in_use() -> set[int]:
    ports = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            ports.add(int(line.split()[1].rsplit(":", 1)[1], 16))
    return ports


def take_domain() -> tuple[int, object]:
    """A ROS_DOMAIN_ID that no other test run holds and no DDS participant uses; and its lock (keep it)."""
    candidates = DOMAINS[:]
    random.shuffle(candidates)
    in_use = _udp_ports_in_use()
    for d in candidates:
        base = 7400 + 250 * d
        if any(base <= p < base + 250 for p in in_use):
            continue
        lock = open(f"/tmp/wbik-ros2-domain-{d}.lock", "w")  # noqa: SIM115 (held for the module's life)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return d, lock
    raise RuntimeError(f"every ROS domain of {DOMAINS[0]}–{DOMAINS[-1]} is in use on this machine")
