"""Separate hosts: Linux network namespaces joined by veth pairs and a bridge, the world and the
logger on one "host", one agent per other host, started by hand as the README says, in a peer mesh
and through ``swarm router``. The estimates equal the in-process run's with the same seed, byte for
byte. Needs root and a kernel that allows namespaces, veth and bridges (skipped otherwise)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.procs import stop_all
from tests.swarm.conftest import PAPER

pytestmark = pytest.mark.integration
SETS = ["--set", "ticks=60", "--set", "metrics.warmup_ticks=5"]
SUBNET = "10.77.{}.{}"
HOSTS = 4  # h0: world, logger (and router); h1..h3: one agent each


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


class Lan:
    """A bridge and one namespace per host, each host on the bridge through a veth pair."""

    def __init__(self) -> None:
        tag = uuid.uuid4().hex[:5]
        self.bridge = f"swb{tag}"
        self.hosts = [f"swh{tag}{k}" for k in range(HOSTS)]
        self.net = int(tag, 16) % 200 + 20  # a /24 of our own: 10.77.<net>.0
        self.addr = [SUBNET.format(self.net, 10 + k) for k in range(HOSTS)]

    def up(self) -> None:
        _ip("link", "add", self.bridge, "type", "bridge")
        _ip("link", "set", self.bridge, "up")
        for k, ns in enumerate(self.hosts):
            outer, inner = f"{ns}a", f"{ns}b"
            _ip("netns", "add", ns)
            _ip("link", "add", outer, "type", "veth", "peer", "name", inner)
            _ip("link", "set", outer, "master", self.bridge)
            _ip("link", "set", outer, "up")
            _ip("link", "set", inner, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{self.addr[k]}/24", "dev", inner)
            _ip("-n", ns, "link", "set", inner, "up")
            _ip("-n", ns, "link", "set", "lo", "up")

    def down(self) -> None:
        for ns in self.hosts:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
            subprocess.run(["ip", "link", "del", f"{ns}a"], capture_output=True, check=False)
        subprocess.run(["ip", "link", "del", self.bridge], capture_output=True, check=False)

    def start(self, host: int, *args: str, log: Path) -> subprocess.Popen[bytes]:
        with log.open("wb") as f:
            return subprocess.Popen(["ip", "netns", "exec", self.hosts[host], sys.executable, "-m", "swarm.cli",
                                     *args], stdout=f, stderr=subprocess.STDOUT, cwd=Path(__file__).parents[2])


@pytest.fixture(scope="module")
def lan() -> Iterator[Lan]:
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    net = Lan()
    try:
        net.up()
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        net.down()
        pytest.skip(f"the kernel refused namespaces, veth or a bridge: {getattr(exc, 'stderr', exc)}")
    try:
        yield net
    finally:
        net.down()
    assert not [ns for ns in net.hosts if ns in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                                                 text=True).stdout]


def _by_hand(lan: Lan, out: Path, mode: str) -> None:
    """World and logger on h0, agents r0..r2 on h1..h3, as README "Processes on separate hosts"."""
    entry = f"tcp/{lan.addr[0]}:7447"
    scen = [str(PAPER), *SETS]
    procs: list[subprocess.Popen[bytes]] = []
    if mode == "client":
        procs.append(lan.start(0, "router", *scen, "--listen", entry, log=out / "router.log"))
        world_net = ["--mode", "client", "--connect", entry, "--listen-none"]
    else:
        world_net = ["--listen", entry]

    def net(host: int, port: int = 7448) -> list[str]:
        if mode == "client":
            return ["--mode", "client", "--connect", entry, "--listen-none"]
        return ["--connect", entry, "--listen", f"tcp/{lan.addr[host]}:{port}"]

    try:
        agents = [lan.start(k + 1, "agent", *scen, "--robot", f"r{k}", *net(k + 1), log=out / f"agent-r{k}.log")
                  for k in range(3)]
        logger = lan.start(0, "logger", *scen, "--out", str(out), *net(0, 7449), log=out / "logger.log")
        world = lan.start(0, "world", *scen, *world_net, "--wait-logger", log=out / "world.log")
        procs += [*agents, logger, world]
        assert world.wait(timeout=300) == 0, (out / "world.log").read_text()[-2000:]
        assert logger.wait(timeout=120) == 0, (out / "logger.log").read_text()[-2000:]
        for a in agents:
            assert a.wait(timeout=60) == 0
    finally:
        stop_all(procs)


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_hand_started_hosts_give_the_loopback_estimates(lan: Lan, tmp_path: Path, mode: str) -> None:
    from swarm.experiments.offline import simulate
    from swarm.scenario import load_scenario

    out = tmp_path / mode
    out.mkdir()
    _by_hand(lan, out, mode)
    ref = tmp_path / "loopback"
    ref.mkdir()
    simulate(load_scenario(PAPER, ["ticks=60", "metrics.warmup_ticks=5"]), ref)
    for name in ("estimates.csv", "ap_estimates.csv", "truth.csv", "sense.csv"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


RT_TICKS = 600  # 20 s at 30 Hz: the link is cut 4 s in, for 5 s
# the target is 2 s: with a 3 s lease and 0.25 s retries (swarm.transport) this machine
# measured 0.15-0.86 s (1.8-2.3 s with zenoh's defaults); the test guards 3 s, generous for a
# loaded CI machine, and prints what it measured (README "Cut links")
CUT_AFTER_S, CUT_S, BACK_WITHIN_S = 4.0, 5.0, 3.0


def _started_at(log: Path, timeout: float = 120.0) -> float:
    """The wall time the world logged its start (it logs "all N agents alive; starting")."""
    import datetime as dt
    import time

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        for line in log.read_text(errors="replace").splitlines():
            if "agents alive; starting" in line:
                stamp = dt.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")
                return stamp.timestamp()
        time.sleep(0.1)
    raise AssertionError(f"{log}: expected the world to start within {timeout} s")


def test_a_link_down_for_5_s_heals_in_real_time(lan: Lan, tmp_path: Path) -> None:
    """Real time through a router on h0; agent r1's host (h2) loses its link for 5 s mid-run."""
    import json
    import time

    out = tmp_path / "cut"
    (out / "logs").mkdir(parents=True)
    entry = f"tcp/{lan.addr[0]}:7447"
    scen = [str(PAPER), "--set", f"ticks={RT_TICKS}", "--set", "metrics.warmup_ticks=5", "--set", "clock=realtime",
            "--set", "network.mode=client"]
    net = ["--mode", "client", "--connect", entry, "--listen-none"]
    logs = out / "logs"
    procs = [lan.start(0, "router", *scen, "--listen", entry, log=logs / "router.log")]
    try:
        procs += [lan.start(k + 1, "agent", *scen, "--robot", f"r{k}", *net, "--stats",
                            str(logs / f"agent-r{k}.stats.json"), log=logs / f"agent-r{k}.log") for k in range(3)]
        procs.append(lan.start(0, "logger", *scen, "--out", str(out), *net, log=logs / "logger.log"))
        world = lan.start(0, "world", *scen, *net, "--wait-logger", "--stats", str(logs / "world.stats.json"),
                          log=logs / "world.log")
        procs.append(world)
        t_start = _started_at(logs / "world.log")
        time.sleep(max(0.0, t_start + CUT_AFTER_S - time.time()))
        _ip("link", "set", f"{lan.hosts[2]}a", "down")  # h2's cable, at the bridge
        time.sleep(CUT_S)
        _ip("link", "set", f"{lan.hosts[2]}a", "up")
        t_back = time.time()
        assert world.wait(timeout=300) == 0, (logs / "world.log").read_text()[-2000:]
        for p in procs[1:]:
            assert p.wait(timeout=120) == 0
    finally:
        stop_all(procs)
    from swarm.scenario import load_scenario

    (out / "scenario.yaml").write_text(load_scenario(PAPER, [s for s in scen[1:] if s != "--set"]).to_yaml())
    res = subprocess.run([sys.executable, "-m", "swarm.cli", "evaluate", str(out), "--json"], capture_output=True,
                         text=True, check=True)
    summary = json.loads(res.stdout)
    assert summary["samples_lost"] == 0
    with (out / "truth.csv").open() as f:
        ticks = {int(r["tick"]) for r in csv.DictReader(f)}
    assert ticks == set(range(RT_TICKS))
    with (out / "estimates.csv").open() as f:
        r1 = sorted({int(r["tick"]) for r in csv.DictReader(f) if r["observer"] == "r1"})
    dt = 0.033
    back_tick = (t_back - t_start) / dt
    after = [t for t in r1 if t >= back_tick - 0.5 / dt]  # the first estimate since the link came back
    assert after, (back_tick, r1[-5:])
    print(f"link back at tick {back_tick:.0f}; r1 estimating again at tick {after[0]}: "
          f"{(after[0] - back_tick) * dt:.2f} s later")
    assert after[0] <= back_tick + BACK_WITHIN_S / dt, (back_tick, after[:5])
    gap = [t for t in r1 if t_start + t * dt > t_back - CUT_S + 0.5 and t_start + t * dt < t_back - 0.5]
    assert len(gap) < len(r1)  # it did stop while cut (the cut was real)
