"""The `swarm-mj` command line run as a user runs it: a subprocess."""

import subprocess
import sys


def cli(*args, cwd=None, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "swarm_mj.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )
