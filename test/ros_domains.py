"""
ROS domains for the tests that start nodes: each test module claims its own block.

A block is held with one lock file per domain (``scp_ros_test_domain_<d>.lock`` in the temporary
folder, as test_backends holds 1-9) for the life of the process, so the modules of one session,
the workers of ``pytest -n`` and a second session on the same machine (another worktree) never
share a domain. Fast DDS refuses domains above 232.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
import tempfile

FIRST, LAST = 10, 232
_held: list = []    # the open lock files: closing one would free its domain


def claim(n: int = 1) -> int:
    """Return the first of ``n`` free consecutive domains (10-232), held till the process exits."""
    folder = Path(tempfile.gettempdir())
    start = FIRST + (os.getpid() * 7) % (LAST - FIRST + 1)   # spread sessions over the range
    span = LAST - FIRST + 1
    for k in range(span):
        base = FIRST + (start - FIRST + k) % span
        if base + n - 1 > LAST:
            continue
        locks = []
        for d in range(base, base + n):
            f = open(folder / f'scp_ros_test_domain_{d}.lock', 'w')
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                f.close()
                break
            locks.append(f)
        if len(locks) == n:
            _held.extend(locks)
            return base
        for f in locks:
            f.close()
    raise RuntimeError(f'no {n} consecutive free ROS domains in {FIRST}-{LAST} '
                       f'(lock files scp_ros_test_domain_*.lock in {folder})')
