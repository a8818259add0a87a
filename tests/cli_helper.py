"""The `swarm-mj` command line run as a user runs it: a subprocess."""

import subprocess
import sys


def cli(*args, cwd=None, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "swarm_mj.cli.main", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


# A child inherits an ignored SIGINT (a shell ignores it in its background
# jobs), and Ctrl-C would then not reach it: this one gets Python's own
# handler, as in a terminal, however the tests were started.
_CTRL_C_AS_IN_A_TERMINAL = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from swarm_mj.cli.main import main; sys.exit(main(sys.argv[1:]))"
)


def start_cli(*args, before: str = ""):
    """The command line started, not waited for: for a test that signals it.
    `before` is Python the child runs first (a test's hook into the command)."""
    return subprocess.Popen(
        [sys.executable, "-c", f"{before}\n{_CTRL_C_AS_IN_A_TERMINAL}", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
