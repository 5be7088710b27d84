"""The tests' ROS domain blocks never overlap: within a process, and between processes."""
from pathlib import Path
import subprocess
import sys
import tempfile

import ros_domains


def test_blocks_claimed_are_disjoint_and_locked_against_other_processes():
    a, b = ros_domains.claim(3), ros_domains.claim(2)
    mine = sorted(set(range(a, a + 3)) | set(range(b, b + 2)))
    assert len(mine) == 5
    assert all(ros_domains.FIRST <= d <= ros_domains.LAST for d in mine)
    # another process (a second worker or session) cannot take any of them while they are held
    files = [str(Path(tempfile.gettempdir()) / f'scp_ros_test_domain_{d}.lock') for d in mine]
    code = ('import fcntl, sys\n'
            'for name in sys.argv[1:]:\n'
            '    f = open(name, "w")\n'
            '    try:\n'
            '        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)\n'
            '        print("took", name)\n'
            '    except BlockingIOError:\n'
            '        pass\n')
    out = subprocess.run([sys.executable, '-c', code, *files], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout == ''
