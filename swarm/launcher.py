"""``swarm run``: every process of a scenario as a separate OS process on this machine.

Order: validate (exit 2, nothing started) -> run folder -> entry node (router in client mode,
the world in peer mode) on the scenario's endpoint -> ``endpoint`` file -> agents, logger, world
-> progress bar until the world ends -> logger and agents end -> recording parts merged ->
``summary.json`` and the table. Ctrl-C/SIGTERM stops every child (SIGTERM, then SIGKILL after
5 s). A child that dies early is named with the tail of its log, and the run exits 1.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import psutil
import zenoh

from agents.realtime import Budgets
from swarm.certs import NODE_IDS, issue_run, node_files
from swarm.errors import DiskError, InputError, MessageError, ProcessFailure
from swarm.evaluation import format_table, write_summary
from swarm.forkserver import ForkServer, ProcHandle, become_subreaper
from swarm.forkserver import enabled as forkserver_enabled
from swarm.frames import to_frame
from swarm.keys import KeySpace
from swarm.lifeline import parented_env
from swarm.messages import Estimate, M, Truth, decode
from swarm.proc import Liveliness, process_usage, write_stats
from swarm.scenario import Restart, Scenario
from swarm.transport import Endpoints, as_tls, free_tcp_locator, open_session, resolve_port_zero

STOP_GRACE_S = 5.0
DISK_PROBE_BYTES = 256 * 1024  # what a restarted child would need at least, written and synced
# agents draw their GP maps into the recording up to this many robots (rerun costs each agent
# about 60 MB and 0.1 ms of CPU a tick; the logger's part is always written)
AGENT_MAPS_MAX_ROBOTS = 5
PROGRESS_TRUTH_TICKS = 50  # truth kept to score the live estimates, which lag a little
PLAIN_PROGRESS_S = 5.0
PROGRESS_RING = 64
PROGRESS_PERIOD_S = 0.1
LOGGER_DRAIN_S = 600.0  # after the world's end: the logger writes whatever it still has queued
WORLD_STOPPED = 130  # the world's code when a signal stopped it early (it sent its end mark)


def child_env() -> dict[str, str]:
    """The environment of a child: one BLAS thread each, since N agents already share the cores
    (threaded BLAS in every agent oversubscribes a small machine and stretches the cycle tail)."""
    env = parented_env()  # and it ends with the launcher, however the launcher ends
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    return env


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    proc: ProcHandle | None = None
    critical: bool = True
    restarts: int = 0
    restart_args: tuple[str, ...] = ()  # added to the command when it is started again
    forks: ForkServer | None = None  # started from the agents' fork server when there is one

    def restart(self) -> None:
        """Start again after a crash: the same command, a fresh recording part (the dead one's
        has no footer), the log appended to."""
        self.restarts += 1
        for flag in ("--rrd", "--rrd-name"):
            if flag in self.argv:
                i = self.argv.index(flag) + 1
                self.argv[i] = str(Path(self.argv[i]).with_suffix(f".restart{self.restarts}.rrd"))
        self.argv += [a for a in self.restart_args if a not in self.argv]
        with self.log_path.open("a") as f:
            code = self.proc.returncode if self.proc is not None else None
            f.write(f"--- swarm run: {self.name} exited with code {code}; restart {self.restarts} ---\n")
        self.start()

    def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        if self.forks is not None and (forked := self.forks.spawn(self.argv, self.log_path)) is not None:
            self.proc = forked
            return
        log = self.log_path.open("ab")
        # own process group: a terminal's Ctrl-C reaches the launcher only, which stops children
        self.proc = subprocess.Popen(self.argv, stdout=log, stderr=subprocess.STDOUT, env=child_env(),
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()

    def tail(self, n: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


@dataclass
class Progress:
    """Live numbers from the launcher's own zenoh session, read by its main loop: ticks and the
    live relative error as one observer sees it (one robot's estimates only: the launcher must not
    load a big swarm)."""

    ticks: int
    observer: str = "r0"
    start: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    truth: dict[int, dict[str, tuple[float, float]]] = field(default_factory=dict)
    tick: int = -1
    err: float = float("nan")

    def on_truth(self, sample: Any) -> None:
        m = _decoded(sample, Truth)
        if m is None:
            return
        if not self.start:
            self.start = {r: (p.x, p.y, p.theta) for r, p in m.robots.items()}
        self.truth[m.tick] = {r: (p.x, p.y) for r, p in m.robots.items()}
        self.tick = max(self.tick, m.tick)
        for t in [t for t in self.truth if t < m.tick - PROGRESS_TRUTH_TICKS]:
            del self.truth[t]

    def on_estimate(self, sample: Any) -> None:
        m = _decoded(sample, Estimate)
        tr, st = (self.truth.get(m.tick), self.start.get(m.robot)) if m is not None else (None, None)
        if m is None or tr is None or st is None or not m.neighbors:
            return
        e2 = [math.dist((n.x, n.y), to_frame(st, *tr[tgt])) ** 2
              for tgt, n in m.neighbors.items() if tgt in tr]
        if e2:
            e = math.sqrt(sum(e2) / len(e2))
            self.err = e if math.isnan(self.err) else 0.9 * self.err + 0.1 * e


def _decoded(sample: Any, kind: type[M]) -> M | None:
    """The message, or None: the agents' inboxes count rejects; the progress bar just skips."""
    try:
        return decode(sample.payload.to_bytes(), kind)
    except MessageError:
        return None


class ProgressView:
    """A rich progress bar on a terminal; a plain line every few seconds otherwise (CI logs)."""

    def __init__(self, ticks: int, quiet: bool) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.last_print = 0.0
        self.bar: Any = None
        if not quiet and self.tty:
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as RichProgress

            self.bar = RichProgress(TextColumn("ticks"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                    TextColumn("{task.fields[info]}"), transient=False)
            self.task = self.bar.add_task("run", total=ticks, info="")

    def __enter__(self) -> ProgressView:
        if self.bar is not None:
            self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()

    def update(self, p: Progress, t0: float) -> None:
        done = p.tick + 1
        rate = done / max(time.monotonic() - t0, 1e-6)
        info = f"{rate:5.1f} ticks/s  live rel. error ({p.observer}) {p.err:.3f} m"
        if self.bar is not None:
            self.bar.update(self.task, completed=done, info=info)
        elif not self.quiet and time.monotonic() - self.last_print > PLAIN_PROGRESS_S:
            self.last_print = time.monotonic()
            print(f"{done}/{p.ticks} ticks  {info}", file=sys.stderr, flush=True)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm.cli", *args]


def run_certs(sc: Scenario, out: Path) -> Path | None:
    """A secure run's certificate folder: the scenario's, or a CA and every node's certificate
    issued for this run under ``out/certs`` (None without TLS)."""
    if not sc.security.tls:
        return None
    if sc.security.certs is not None:
        return Path(sc.security.certs)
    folder = out / "certs"
    issue_run(folder, sc.robots.ids, sc.name)
    return folder


def machine_budgets(sc: Scenario) -> Budgets:
    """Each agent's real-time budgets when all of the scenario's agents share this machine."""
    return Budgets.for_machine(sc.robots.count, sc.speed / sc.dt, psutil.cpu_count(logical=True) or 1)


def plan(sc: Scenario, out: Path, scenario_file: Path, entry: str, recording_id: str,
         certs: Path | None = None, viewer_url: str | None = None) -> list[Child]:
    logs = out / "logs"
    live = ["--viewer-url", viewer_url] if viewer_url else []
    mode = sc.network.mode
    secure = ["--certs", str(certs)] if certs is not None else []
    common = [str(scenario_file), "--mode", mode, *secure]
    kids: list[Child] = []
    if mode == "client":
        kids.append(Child("router", _cli("router", str(scenario_file), "--listen", entry, *secure,
                                         "--stats", str(logs / "router.stats.json")), logs / "router.log"))
        world_net = ["--connect", entry, "--listen-none"]
    else:
        world_net = ["--listen", entry]
    peer_net = ["--connect", entry] + (["--listen", "tcp/127.0.0.1:0"] if mode == "peer" else ["--listen-none"])
    maps = sc.robots.count <= AGENT_MAPS_MAX_ROBOTS
    b = machine_budgets(sc)
    budgets = ["--refit-budget", f"{b.refit_ms_per_sample:.4g}", "--gossip-budget", f"{b.gossip_per_s:.4g}",
               "--first-fit-spread", str(b.first_fit_spread)]
    for rid in sc.robots.ids:
        rrd = ["--rrd", str(logs / f"agent-{rid}.rrd"), "--recording-id", recording_id, *live] if maps else []
        kids.append(Child(f"agent-{rid}", _cli("agent", *common, "--robot", rid, *peer_net,
                                              "--stats", str(logs / f"agent-{rid}.stats.json"), *rrd,
                                              *budgets, "--sched-batch",
                                              "--checkpoint", str(out / "checkpoints" / f"{rid}.jsonl")),
                          logs / f"agent-{rid}.log"))
    kids.append(Child("logger", _cli("logger", *common, "--out", str(out), *peer_net,
                                     "--stats", str(logs / "logger.stats.json"),
                                     "--recording-id", recording_id, "--rrd-name", "logs/logger.rrd", *live),
                      logs / "logger.log", restart_args=("--append",)))
    kids.append(Child("world", _cli("world", *common, *world_net, "--wait-logger",
                                    "--stats", str(logs / "world.stats.json"),
                                    "--checkpoint", str(out / "checkpoints" / "world.jsonl")), logs / "world.log"))
    return kids


def start_forkserver(kids: list[Child], out: Path) -> ForkServer | None:
    """The agents' fork server (:mod:`swarm.forkserver`) where this machine allows it: each agent
    then skips the 0.55 s of imports the server did once."""
    if not forkserver_enabled() or not become_subreaper():
        return None
    forks = ForkServer(out / "logs" / "forkserver.log", child_env())
    for k in kids:
        if k.name.startswith("agent-"):
            k.forks = forks
    return forks


def stop_all(kids: list[Child], grace: float = STOP_GRACE_S) -> None:
    for k in kids:
        if k.proc and k.proc.poll() is None:
            try:
                os.killpg(k.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace
    for k in kids:
        if k.proc is None:
            continue
        try:
            k.proc.wait(timeout=max(0.05, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            try:
                os.killpg(k.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            k.proc.wait()


def merge_recordings(out: Path) -> None:
    """Merge the logger's and agents' part files into ``recording.rrd`` (one recording id)."""
    logs = out / "logs"
    parts = [str(p) for p in [logs / "logger.rrd", *sorted(logs.glob("logger.restart*.rrd")),
                              *sorted(logs.glob("agent-*.rrd"))]
             if p.exists() and p.stat().st_size > 0]
    target = out / "recording.rrd"
    if parts:
        res = subprocess.run([rerun_binary(), "rrd", "merge", "--continue-on-error", "-o", str(target), *parts],
                             capture_output=True, timeout=120, check=False)
        if res.returncode == 0 and target.exists():
            return
        # fall back to the logger's own part: complete, if without the agents' maps
        shutil.copyfile(parts[0], target)


def _wait_logger(logger: Child, stopping: threading.Event, limit_s: float) -> ProcessFailure | None:
    """The logger drains everything up to the world's end mark, however slow: wait for it."""
    assert logger.proc is not None
    t0 = time.monotonic()
    while logger.proc.poll() is None:
        if stopping.is_set():
            return None
        if time.monotonic() - t0 > limit_s:
            return ProcessFailure("logger", f"expected to finish writing within {limit_s:.0f} s of the "
                                  "world's end, still writing (files are partial)", logger.tail())
        time.sleep(0.1)
    if logger.proc.returncode != 0:
        return ProcessFailure("logger", f"exited with code {logger.proc.returncode}", logger.tail())
    return None


def disk_problem(out: Path) -> str | None:
    """Why the run folder cannot take more data (full, read-only, gone), or None: a restarted
    process would only fail again there."""
    probe = out / "logs" / ".writable"
    try:
        with probe.open("wb") as f:
            f.write(b"\0" * DISK_PROBE_BYTES)
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        return f"run folder {out}: {exc.strerror or exc} (errno {exc.errno})"
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()
    return None


def _supervise(kids: list[Child], world: Child, policy: Restart, out: Path) -> ProcessFailure | None:
    """Restart a child that crashed (``policy``: agents and the logger while the world runs, the
    world unless it finished or a signal stopped it); otherwise a child that died before the world
    ended, named with its log's tail (None: all well, or the world ended). A child that failed on
    a run folder that takes no more data is not restarted: the run fails, naming both."""
    for k in kids:
        if k.proc is None or k.proc.poll() is None:
            continue
        if k.proc.returncode not in (0, WORLD_STOPPED) and (why := disk_problem(out)) is not None:
            return ProcessFailure(k.name, f"exited with code {k.proc.returncode}; {why}", k.tail())
        if k is world:
            continue
        if k.proc.returncode != 0 and _may_restart(k, world, policy):
            k.restart()
            continue
        if k.proc.returncode != 0:
            return ProcessFailure(k.name, f"exited with code {k.proc.returncode}", k.tail())
        if k.name.startswith("agent"):
            # agents leave right after the world finishes: give the world a moment before
            # calling a clean agent exit premature
            assert world.proc is not None
            try:
                world.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                return ProcessFailure(k.name, "exited before the run ended", k.tail())
    assert world.proc is not None
    if world.proc.poll() not in (None, 0, WORLD_STOPPED) and _may_restart(world, world, policy):
        world.restart()  # it resumes from its journal; agents and logger wait for it
    return None


def _may_restart(k: Child, world: Child, policy: Restart) -> bool:
    """Agents, the logger and the router while the world runs (the router on the same endpoint:
    zenoh clients reconnect by themselves); the world itself unless it finished."""
    assert world.proc is not None
    if not policy.enabled or k.restarts >= policy.max_per_process:
        return False
    return k is world or world.proc.poll() is None


def rerun_binary() -> str:
    return shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")


def open_viewer() -> str:
    """Start the rerun viewer with its gRPC server on a free port; the URL processes stream to."""
    port = int(free_tcp_locator().rsplit(":", 1)[1])
    subprocess.Popen([rerun_binary(), "--port", str(port)], start_new_session=True,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return f"rerun+http://127.0.0.1:{port}/proxy"


def run(sc: Scenario, out: Path | None = None, viewer: bool = False, quiet: bool = False,
        viewer_url: str | None = None) -> int:
    t_start = time.monotonic()
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out = out or Path("runs") / f"{sc.name}-{stamp}"
    scenario_file = out / "scenario.yaml"
    entry = resolve_port_zero(sc.network.listen)[0]
    try:
        (out / "logs").mkdir(parents=True, exist_ok=True)
        scenario_file.write_text(sc.to_yaml())
        certs = run_certs(sc, out)
        (out / "endpoint").write_text((as_tls(entry) if certs else entry) + "\n")
    except OSError as exc:  # nothing started yet
        raise ProcessFailure("launcher", str(DiskError(out, exc))) from None
    # the id every process would derive by itself: parts from hand-started hosts join the same recording
    recording_id = sc.recording_id
    if viewer and viewer_url is None:
        viewer_url = open_viewer()  # the logger's recording and the agents' maps, live
    kids = plan(sc, out, scenario_file, entry, recording_id, certs, viewer_url)
    forks = start_forkserver(kids, out)
    world = next(k for k in kids if k.name == "world")
    logger = next(k for k in kids if k.name == "logger")
    stopping = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stopping.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    failure: ProcessFailure | None = None
    progress = Progress(sc.ticks, observer=sc.robots.ids[0])
    startup_s = float("nan")
    try:
        for k in kids:
            k.start()
        keys = KeySpace(sc.ns_name)
        watch = Endpoints("client" if sc.network.mode == "client" else "peer", (), (entry,), False,
                          tls=node_files(certs, "monitor", NODE_IDS["monitor"]) if certs else None)
        with open_session(watch) as session, ProgressView(sc.ticks, quiet) as view:
            # rings: the progress bar wants the newest samples, read in its own time, and must never
            # hold zenoh back
            subs = [(session.declare_subscriber(keys.truth, zenoh.handlers.RingChannel(PROGRESS_RING)),
                     progress.on_truth),
                    (session.declare_subscriber(keys.estimate(progress.observer),
                                                zenoh.handlers.RingChannel(PROGRESS_RING)), progress.on_estimate)]
            alive = Liveliness(session, keys)
            want = set(sc.robots.ids)
            while not stopping.is_set():
                assert world.proc is not None
                if math.isnan(startup_s) and want <= alive.alive("agent"):
                    startup_s = time.monotonic() - t_start
                failure = _supervise(kids, world, sc.restart, out)
                if failure or world.proc.poll() is not None:
                    break
                for sub, handle in subs:
                    while (sample := sub.try_recv()) is not None:
                        handle(sample)
                view.update(progress, t_start)
                time.sleep(PROGRESS_PERIOD_S)
            view.update(progress, t_start)
            for sub, _ in subs:
                sub.undeclare()
            alive.close()
        if failure is None and not stopping.is_set():
            assert world.proc is not None
            if world.proc.returncode != 0:
                failure = ProcessFailure("world", f"exited with code {world.proc.returncode}", world.tail())
            else:
                failure = _wait_logger(logger, stopping, LOGGER_DRAIN_S)
    finally:
        stop_all(kids)
        if forks is not None:
            forks.close()
        for s, h in old.items():
            signal.signal(s, h)
    summary = None
    try:
        merge_recordings(out)
        write_stats(str(out / "logs" / "launcher.stats.json"),
                    {"wall_s": round(time.monotonic() - t_start, 3), "startup_s": round(startup_s, 3),
                     "restarts": sum(k.restarts for k in kids),
                     "restarts_by_process": {k.name: k.restarts for k in kids if k.restarts},
                     "forkserver": "off" if forks is None else forks.failed or "used",
                     "forkserver_cpu_s": round(forks.cpu_s, 3) if forks is not None else 0.0,
                     **process_usage()})
        summary = write_summary(out)
    except InputError:  # the logger never got going: nothing to evaluate, and the failure says why
        pass
    except OSError as exc:  # the run folder takes no more: what is there stays as it is
        failure = failure or ProcessFailure("launcher", str(DiskError(out, exc)))
    if failure is not None:
        print(f"error: {failure}", file=sys.stderr)
        if failure.log_tail:
            print(f"--- last lines of {failure.name}'s log ---\n{failure.log_tail}", file=sys.stderr)
        return 1
    if stopping.is_set():
        print(f"interrupted; partial results in {out}", file=sys.stderr)
        return 130
    assert summary is not None
    print(format_table(summary))
    print(f"\nrun folder: {out}\nrecording:  rerun {out / 'recording.rrd'}")
    return 0
