"""The agents' fork server: import the estimation stack once, fork every agent from it.

Each agent process spends 0.55-0.6 s of CPU importing numpy, scipy and pydantic before it does
anything (RESULTS 15): at 50 robots on two cores that is 30 s of CPU before the first tick. ``swarm
run`` therefore starts one fork server (``python -m swarm.forkserver``) that imports
:data:`PRELOAD`, and asks it for each agent (a JSON line: the ``swarm`` arguments and the log
file). The server forks twice, so the agent is re-parented to the launcher, which made itself a
child subreaper (Linux ``prctl``): the launcher waits for, signals and restarts it as it does a
``subprocess`` child (:class:`ForkedProc`). The agent becomes its own session, writes to its
log, carries the command line of ``python -m swarm.cli agent ...`` (``setproctitle``) and runs
:func:`swarm.cli.main` as that command would.

Zenoh is never imported here (a zenoh runtime does not survive a fork): each agent opens its own
session after the fork. The server stays single-threaded (OS threads, checked before every fork: a
fork copies one thread only; the launcher's one-BLAS-thread environment keeps OpenBLAS from
starting a pool). Where anything of this is unavailable the launcher starts agents with
``subprocess`` as before; ``SWARM_FORKSERVER=0`` asks for that.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import gc
import importlib
import json
import os
import select
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import IO, Protocol

import psutil

# everything an agent imports before its session opens, zenoh and rerun left out
PRELOAD = ("agents.core", "agents.checkpoint", "swarm.cli", "swarm.certs", "threadpoolctl")
PR_SET_CHILD_SUBREAPER = 36  # linux/prctl.h
REPLY_TIMEOUT_S = 60.0  # the first reply waits for the imports, on a machine that may be busy
WAIT_POLL_S = 0.01
DISABLE_ENV = "SWARM_FORKSERVER"
CLI_MODULE = "swarm.cli"


class ProcHandle(Protocol):
    """What the launcher needs of a child process: ``subprocess.Popen``'s subset."""

    pid: int
    returncode: int | None

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...


class ForkedProc:
    """A child the fork server started and the launcher inherited (its subreaper): polled and
    waited for like a ``Popen``, the exit code as ``Popen`` gives it (``-N`` for signal N)."""

    def __init__(self, pid: int, argv: list[str]) -> None:
        self.pid = pid
        self.args = argv
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: its code is lost
                self.returncode = 1
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while (code := self.poll()) is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(WAIT_POLL_S)
        return code


def become_subreaper() -> bool:
    """Make this process the parent of its descendants' orphans (Linux only); False if it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


class ForkServer:
    """The launcher's end: starts the server and asks it for children; ``None`` from
    :meth:`spawn` means the server is gone or did not answer (the caller falls back to
    ``subprocess``)."""

    def __init__(self, log_path: Path, env: dict[str, str]) -> None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with log_path.open("ab") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "swarm.forkserver"], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=log, env=env, start_new_session=True)
        self.failed = ""
        self.cpu_s = float("nan")  # known once closed: the imports every forked agent skipped

    def spawn(self, argv: list[str], log_path: Path) -> ForkedProc | None:
        """``argv`` as for ``subprocess`` (``python -m swarm.cli ...``); its output appended to ``log_path``."""
        prefix = [sys.executable, "-m", CLI_MODULE]
        if self.failed or argv[:3] != prefix:
            return None
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(json.dumps({"argv": argv[3:], "log": str(log_path)}).encode() + b"\n")
            self.proc.stdin.flush()
            ready, _, _ = select.select([self.proc.stdout], [], [], REPLY_TIMEOUT_S)
            line = self.proc.stdout.readline() if ready else b""
            pid = int(json.loads(line)["pid"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self.failed = f"fork server gave no child ({exc or 'no reply'})"
            self.close()
            return None
        return ForkedProc(pid, argv)

    def close(self) -> None:
        """End the server (its children live on); its CPU seconds kept in ``cpu_s``."""
        with contextlib.suppress(psutil.Error):
            t = psutil.Process(self.proc.pid).cpu_times()
            self.cpu_s = t.user + t.system
        with contextlib.suppress(OSError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def enabled() -> bool:
    return os.environ.get(DISABLE_ENV, "1") != "0" and hasattr(os, "fork")


def _become(argv: list[str], log: str) -> None:
    """In the forked agent: its own session, the log as its output, its command line; never returns."""
    code = 1
    try:
        os.setsid()
        out = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(out, 1)
        os.dup2(out, 2)
        os.close(out)
        os.close(null)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        import setproctitle

        setproctitle.setproctitle(" ".join([sys.executable, "-m", CLI_MODULE, *argv]))
        cli = importlib.import_module(CLI_MODULE)
        sys.argv = [str(cli.__file__), *argv]
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # a forked child must never return into the server's loop
        traceback.print_exc()
    finally:
        with contextlib.suppress(BaseException):
            atexit._run_exitfuncs()  # what the interpreter's exit would run (rerun's flush)
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def _read_all(fd: int) -> bytes:
    data = b""
    while chunk := os.read(fd, 64):
        data += chunk
    return data


def spawn(argv: list[str], log: str) -> int:
    """Fork twice: the middle process exits at once, so the agent is re-parented to the nearest
    subreaper (the launcher); the agent's pid comes back through a pipe."""
    # OS threads, not only Python's: a BLAS pool started by an import would be lost in the child
    if (n := psutil.Process().num_threads()) != 1:
        raise RuntimeError(f"expected a single-threaded fork server, found {n} threads")
    r, w = os.pipe()
    middle = os.fork()
    if middle == 0:
        try:
            os.close(r)
            agent = os.fork()
            if agent == 0:
                os.close(w)
                _become(argv, log)
            os.write(w, str(agent).encode())
        finally:
            os._exit(0)  # never back into the server's loop
    os.close(w)
    pid = _read_all(r)
    os.close(r)
    os.waitpid(middle, 0)
    return int(pid)


def serve(requests: IO[bytes], replies: IO[bytes]) -> int:
    for name in PRELOAD:
        importlib.import_module(name)
    if "zenoh" in sys.modules:
        raise RuntimeError("expected zenoh unimported in the fork server, found it loaded by the preload")
    # the preloaded objects out of the collector's generations: a child's full collection
    # neither scans them nor writes to their pages (which would copy them into every agent)
    gc.freeze()
    for line in requests:
        req = json.loads(line)
        replies.write(json.dumps({"pid": spawn(list(req["argv"]), str(req["log"]))}).encode() + b"\n")
        replies.flush()
    return 0


if __name__ == "__main__":
    from swarm.lifeline import die_with_parent

    die_with_parent()  # the launcher's child: it ends with the launcher (its agents do too)
    sys.exit(serve(sys.stdin.buffer, sys.stdout.buffer))
