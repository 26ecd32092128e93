"""A child process of ours ends when the process that started it ends, however that one ended.

``swarm run`` starts every process in its own session (a terminal's Ctrl-C reaches the launcher
only, which stops them in order), and ``swarm bench`` starts a ``swarm run`` or a replay per
trial. So when a parent was SIGKILLed (or crashed), its children went on running: a killed
bench left its trial's world, agents and logger writing the trial folder that the restarted bench
then wrote again. A parent that starts a child with :func:`parented_env` names itself in
:data:`PARENT_ENV`; the child calls :func:`die_with_parent` first, which asks Linux for SIGTERM
when its parent goes (``prctl(PR_SET_PDEATHSIG)``) and so flushes and exits as on any SIGTERM.

Nothing heavy here: every swarm command and the agents' fork server import this first (no zenoh,
no numpy; psutil only where a forked agent waits to be re-parented).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import time

PARENT_ENV = "SWARM_PARENT_PID"
PR_SET_PDEATHSIG = 1  # linux/prctl.h
# A forked agent (swarm.forkserver) is re-parented to the launcher when the fork server's middle
# process exits, a moment after the fork: it waits this long for that before it gives up
REPARENT_WAIT_S = 10.0
REPARENT_POLL_S = 0.005
# the exit code of a child whose parent had gone before it could ask to follow it
ORPHAN_EXIT = 1


def parented_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: this process's environment) naming this process as the child's parent."""
    out = dict(os.environ if env is None else env)
    out[PARENT_ENV] = str(os.getpid())
    return out


def _set_pdeathsig(sig: int) -> bool:
    """Ask the kernel for ``sig`` when this process's parent ends (Linux only; False elsewhere)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def die_with_parent(wait_s: float = REPARENT_WAIT_S) -> bool:
    """With :data:`PARENT_ENV` set: SIGTERM to this process when that parent ends. It waits up to
    ``wait_s`` for the parent to become that process (a forked agent's re-parenting), and exits
    with :data:`ORPHAN_EXIT` if the parent is gone before the request took hold (the check after
    the ``prctl`` closes that race). Returns whether the request is in place."""
    want = os.environ.get(PARENT_ENV)
    if not want or not want.isdigit():
        return False
    parent = int(want)
    deadline = time.monotonic() + wait_s
    while os.getppid() != parent:
        import psutil  # here: only a forked agent waits, and most processes never get this far

        if os.getppid() == 1 or time.monotonic() > deadline or not psutil.pid_exists(parent):
            sys.stderr.write(f"error: expected parent process {parent}, found it gone (parent now "
                             f"{os.getppid()}): exiting\n")
            sys.stderr.flush()
            os._exit(ORPHAN_EXIT)
        time.sleep(REPARENT_POLL_S)
    if not _set_pdeathsig(signal.SIGTERM):
        return False
    if os.getppid() != parent:  # it ended between the check and the request
        os._exit(ORPHAN_EXIT)
    return True
