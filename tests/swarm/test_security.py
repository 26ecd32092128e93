"""Secure swarm: certificates, mutual TLS and the router's access control, on loopback with a real
``swarm router`` process and real zenoh client sessions."""

from __future__ import annotations

import contextlib
import json
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from swarm.certs import common_name, issue, issue_run, node_files, revoke
from swarm.history import TRUTH, estimate_history, sense_history, truth_history
from swarm.keys import KeySpace
from swarm.status import collect, serve
from swarm.transport import Endpoints, free_tcp_locator, make_config, query_all
from tests.procs import wait_listening
from tests.swarm.conftest import PAPER, run_paper

pytestmark = pytest.mark.serial  # real zenoh sessions on loopback ports: not beside other tests

KEYS = KeySpace("paper-3robots")
JOIN_TIMEOUT_MS = 3000
WAIT_S = 20.0


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "swarm.cli", *args], capture_output=True, text=True,
                          timeout=60, check=False)


def test_certs_cli_writes_private_keys_0600_and_never_overwrites(tmp_path: Path) -> None:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    ca = tmp_path / "ca"
    assert _cli("certs", "init", str(ca)).returncode == 0
    res = _cli("certs", "issue", str(ca), "agent", "r1", "--host", "10.0.0.7")
    assert res.returncode == 0, res.stderr
    for key in (ca / "ca.key", ca / "agent-r1.key"):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600
    cert = x509.load_pem_x509_certificate((ca / "agent-r1.crt").read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "agent-r1"
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "localhost" in sans.get_values_for_type(x509.DNSName)
    assert {str(ip) for ip in sans.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "10.0.0.7"}
    before = (ca / "agent-r1.crt").read_bytes()
    again = _cli("certs", "issue", str(ca), "agent", "r1")
    assert again.returncode == 2 and "--force" in again.stderr
    assert (ca / "agent-r1.crt").read_bytes() == before  # nothing touched
    assert _cli("certs", "init", str(ca)).returncode == 2
    assert _cli("certs", "issue", str(ca), "agent", "r1", "--force").returncode == 0
    bad = _cli("certs", "issue", str(ca), "admin", "x")
    assert bad.returncode == 2 and "ROLE" in bad.stderr


@contextlib.contextmanager
def _router(folder: Path, log_path: Path) -> Iterator[str]:
    """A secure ``swarm router`` on a free port with ``folder``'s certificates; its locator."""
    entry = free_tcp_locator()
    with log_path.open("w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", str(PAPER), "--set",
                                 "security.tls=true", "--certs", str(folder), "--listen", entry],
                                stdout=log, stderr=subprocess.STDOUT)
        try:
            wait_listening(entry, proc)  # a loaded machine starts the router slower than a join times out
            yield entry
        finally:
            proc.terminate()
            proc.wait(timeout=20)


@pytest.fixture(scope="module")
def secure_router(tmp_path_factory) -> Iterator[tuple[str, Path]]:
    folder = tmp_path_factory.mktemp("certs")
    issue_run(folder, ["r0", "r1", "r2"], "test")
    with _router(folder, folder / "router.log") as entry:
        yield entry, folder


def _session(entry: str, files: object | None) -> zenoh.Session:
    """A client of the router; joining fails fast instead of retrying forever."""
    conf = make_config(Endpoints("client", (), (entry,), False, tls=files))  # type: ignore[arg-type]
    if files is None:  # a plain client still speaks to the TLS endpoint
        conf.insert_json5("connect/endpoints", json.dumps(["tls/" + entry[4:]]))
    conf.insert_json5("connect/timeout_ms", str(JOIN_TIMEOUT_MS))
    conf.insert_json5("connect/exit_on_failure", "true")
    return zenoh.open(conf)


def _as(entry: str, folder: Path, role: str, ident: str) -> zenoh.Session:
    return _session(entry, node_files(folder, role, ident))


class Heard:
    """Payloads heard on a key expression, with an event for the one that ends a test."""

    def __init__(self, session: zenoh.Session, key: str, last: bytes) -> None:
        self.got: list[tuple[str, bytes]] = []
        self.done = threading.Event()
        self._last = last
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        self.got.append((str(sample.key_expr), payload))
        if payload == self._last:
            self.done.set()


def _wait_until_heard(pub: zenoh.Session, key: str, payload: bytes, heard: Heard) -> None:
    """Put ``payload`` on ``key`` until ``heard`` has it (subscriptions take a moment to reach the
    router); everything the same session put before it has then arrived too, in order."""
    for _ in range(int(WAIT_S / 0.2)):
        pub.put(key, payload)
        if heard.done.wait(0.2):
            return
    raise AssertionError(f"{key}: the allowed message never arrived")


def test_a_node_without_a_certificate_cannot_join(secure_router: tuple[str, Path]) -> None:
    entry, folder = secure_router
    with _as(entry, folder, "agent", "r0"):
        pass  # the same endpoint takes a node with the run's certificate
    with pytest.raises(zenoh.ZError):
        _session(entry, None)


def test_a_certificate_from_another_ca_cannot_join(secure_router: tuple[str, Path], tmp_path: Path) -> None:
    entry, _ = secure_router
    issue_run(tmp_path, ["r1"], "intruder")  # the same names, a CA the router does not trust
    with pytest.raises(zenoh.ZError):
        _as(entry, tmp_path, "agent", "r1")


def test_agent_r1_puts_only_its_own_keys(secure_router: tuple[str, Path]) -> None:
    entry, folder = secure_router
    with _as(entry, folder, "agent", "r1") as r1, _as(entry, folder, "agent", "r0") as r0, \
            _as(entry, folder, "logger", "l0") as logger:
        gossip = Heard(r0, KEYS.all_gossip, b"done")
        world = Heard(logger, f"{KEYS.ns}/world/**", b"never")
        for key in (KEYS.gossip("r2"), KEYS.truth, KEYS.sense("r0"), KEYS.cmd("r2")):
            r1.put(key, b"forged")
        _wait_until_heard(r1, KEYS.gossip("r1"), b"done", gossip)
        assert {k for k, _ in gossip.got} == {KEYS.gossip("r1")}  # r2's gossip was never forged
        assert world.got == []  # nothing of r1's reached NS/world/**


def test_agents_receive_no_truth(secure_router: tuple[str, Path]) -> None:
    entry, folder = secure_router
    with _as(entry, folder, "world", "w0") as world, _as(entry, folder, "agent", "r0") as r0, \
            _as(entry, folder, "logger", "l0") as logger:
        truth_at_agent = Heard(r0, KEYS.truth, b"never")
        sense = Heard(r0, KEYS.sense("r0"), b"sense")
        truth_at_logger = Heard(logger, KEYS.truth, b"truth")
        _wait_until_heard(world, KEYS.truth, b"truth", truth_at_logger)  # the logger may hear it
        _wait_until_heard(world, KEYS.sense("r0"), b"sense", sense)  # r0 hears its own sense ...
        # ... so both of r0's subscriptions are in place at the router: truth once more, then a
        # second sense as the marker that everything put before it has arrived
        world.put(KEYS.truth, b"truth-late")
        sense.done.clear()
        sense._last = b"sense2"
        _wait_until_heard(world, KEYS.sense("r0"), b"sense2", sense)
        assert truth_at_agent.got == []  # ... and never the truth


@pytest.mark.integration
def test_secure_run_gives_exactly_the_estimates_of_a_plain_run(tmp_path: Path) -> None:
    outs = {}
    for name, sets in (("plain", []), ("secure", ["security.tls=true"])):
        out = tmp_path / name
        res = run_paper(out, "ticks=60", "metrics.warmup_ticks=5", *sets)
        assert res.returncode == 0, res.stderr
        outs[name] = out
    assert (outs["secure"] / "endpoint").read_text().startswith("tls/")
    assert (outs["secure"] / "certs" / f"{common_name('agent', 'r0')}.key").exists()
    for f in ("estimates.csv", "ap_estimates.csv", "truth.csv", "sense.csv"):
        assert (outs["plain"] / f).read_bytes() == (outs["secure"] / f).read_bytes(), f


def test_issue_refuses_a_folder_without_a_ca(tmp_path: Path) -> None:
    from swarm.errors import InputError

    with pytest.raises(InputError, match="swarm certs init"):
        issue(tmp_path, "agent", "r0")


def test_agent_r1_declares_only_its_own_liveliness_token(secure_router: tuple[str, Path]) -> None:
    entry, folder = secure_router
    with _as(entry, folder, "agent", "r1") as r1, _as(entry, folder, "logger", "l0") as logger:
        seen: list[str] = []
        mine = threading.Event()

        def on_token(sample: zenoh.Sample) -> None:
            seen.append(str(sample.key_expr))
            if str(sample.key_expr) == KEYS.alive("agent", "r1"):
                mine.set()

        # with history: tokens declared before this subscription reached the router are reported too
        sub = logger.liveliness().declare_subscriber(KEYS.alive_all(), on_token, history=True)
        forged = r1.liveliness().declare_token(KEYS.alive("agent", "r2"))
        own = r1.liveliness().declare_token(KEYS.alive("agent", "r1"))
        assert mine.wait(WAIT_S), seen
        assert KEYS.alive("agent", "r2") not in seen
        own.undeclare()
        forged.undeclare()
        sub.undeclare()


def test_agent_r1_may_fetch_only_its_own_sense_history(secure_router: tuple[str, Path]) -> None:
    entry, folder = secure_router
    with _as(entry, folder, "world", "w0") as world, _as(entry, folder, "agent", "r1") as r1:
        history = sense_history(KEYS, ticks=10)
        for rid in ("r0", "r1"):
            history.add(rid, 0, f"{rid}-sense".encode())
        q = world.declare_queryable(KEYS.all_history, history.on_query)
        try:
            got: list[tuple[str, bytes]] = []
            for _ in range(int(WAIT_S / 0.2)):  # the queryable takes a moment to reach the router
                got = query_all(r1, KEYS.history("r1"), timeout=0.2)
                if got:
                    break
            assert got == [(KEYS.history("r1"), b"r1-sense")]
            assert query_all(r1, KEYS.history("r0"), timeout=1.0) == []  # r0's samples: denied
            assert query_all(r1, KEYS.all_history, timeout=1.0) == []
        finally:
            q.undeclare()


def test_only_the_logger_fetches_the_truth_and_every_agents_estimates(secure_router: tuple[str, Path]) -> None:
    entry, folder = secure_router
    with _as(entry, folder, "world", "w0") as world, _as(entry, folder, "agent", "r1") as r1, \
            _as(entry, folder, "agent", "r0") as r0, _as(entry, folder, "logger", "l0") as logger:
        truths, estimates = truth_history(KEYS, ticks=10), estimate_history(KEYS, "r1", ticks=10)
        truths.add(TRUTH, 0, b"truth-0")
        estimates.add("r1", 0, b"r1-estimate-0")
        qs = [world.declare_queryable(KEYS.truth_history, truths.on_query),
              r1.declare_queryable(KEYS.estimate_history("r1"), estimates.on_query)]
        try:
            got: list[tuple[str, bytes]] = []
            for _ in range(int(WAIT_S / 0.2)):  # both queryables take a moment to reach the router
                got = (query_all(logger, KEYS.truth_history, timeout=0.2)
                       + query_all(logger, KEYS.all_estimate_history, timeout=0.2))
                if len(got) == 2:
                    break
            assert sorted(got) == [(KEYS.estimate_history("r1"), b"r1-estimate-0"), (KEYS.truth_history, b"truth-0")]
            assert query_all(r0, KEYS.estimate_history("r1"), timeout=1.0) == []  # a peer may not ask
            assert query_all(r0, KEYS.truth_history, timeout=1.0) == []  # nor an agent for the truth
        finally:
            for q in qs:
                q.undeclare()


def test_only_the_monitor_reads_the_status_of_the_run(secure_router: tuple[str, Path]) -> None:
    entry, folder = secure_router
    with _as(entry, folder, "agent", "r1") as r1, _as(entry, folder, "monitor", "m0") as monitor, \
            _as(entry, folder, "agent", "r0") as r0:
        q = serve(r1, KEYS, "agent", "r1", lambda: 42)
        r1_token = r1.liveliness().declare_token(KEYS.alive("agent", "r1"))
        try:
            nodes = []
            # The queryable and the token reach the router separately: wait for both.
            for _ in range(int(WAIT_S / 0.2)):
                nodes = [n for n in collect(monitor, KEYS.ns, timeout=0.2) if n.tick == 42]
                if nodes and all(n.alive for n in nodes):
                    break
            assert [(n.role, n.ident, n.alive) for n in nodes] == [("agent", "r1", True)]
            assert query_all(r0, KEYS.all_status, timeout=1.0) == []  # an agent may not ask
        finally:
            r1_token.undeclare()
            q.undeclare()


def test_revoke_writes_the_deny_list_and_a_crl_signed_by_the_ca(tmp_path: Path) -> None:
    from cryptography import x509

    from swarm.certs import revoked_names, revoked_robots

    issue_run(tmp_path, ["r0", "r1"], "test")
    assert _cli("certs", "revoke", str(tmp_path), "agent", "r1").returncode == 0
    assert _cli("certs", "revoke", str(tmp_path), "agent", "r1").returncode == 0  # twice: listed once
    assert revoked_names(tmp_path) == {"agent-r1"}
    assert revoked_robots(node_files(tmp_path, "world", "w0")) == {"r1"}
    crl = x509.load_pem_x509_crl((tmp_path / "ca.crl").read_bytes())
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.crt").read_bytes())
    assert crl.is_signature_valid(ca.public_key())  # type: ignore[arg-type]
    serial = x509.load_pem_x509_certificate((tmp_path / "agent-r1.crt").read_bytes()).serial_number
    assert crl.get_revoked_certificate_by_serial_number(serial) is not None and len(list(crl)) == 1
    bad = _cli("certs", "revoke", str(tmp_path), "agent", "r7")
    assert bad.returncode == 2 and "agent-r7.crt" in bad.stderr


@pytest.fixture
def router_revoking_r1(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    folder = tmp_path / "certs"
    issue_run(folder, ["r0", "r1", "r2"], "test")
    revoke(folder, "agent", "r1")
    with _router(folder, tmp_path / "router.log") as entry:
        yield entry, folder
    assert "refusing revoked certificates: agent-r1" in (tmp_path / "router.log").read_text()


def test_a_revoked_agent_can_neither_publish_nor_declare_its_token_nor_hear(router_revoking_r1) -> None:
    entry, folder = router_revoking_r1
    with _as(entry, folder, "agent", "r1") as r1, _as(entry, folder, "agent", "r0") as r0, \
            _as(entry, folder, "agent", "r2") as r2, _as(entry, folder, "logger", "l0") as logger:
        tokens: list[str] = []
        lv = logger.liveliness().declare_subscriber(KEYS.alive_all(), lambda s: tokens.append(str(s.key_expr)),
                                                    history=True)
        at_r1 = Heard(r1, KEYS.all_gossip, b"never")
        gossip = Heard(r0, KEYS.all_gossip, b"done")
        tok1 = r1.liveliness().declare_token(KEYS.alive("agent", "r1"))
        tok2 = r2.liveliness().declare_token(KEYS.alive("agent", "r2"))
        for _ in range(5):
            r1.put(KEYS.gossip("r1"), b"from a stolen certificate")
        # r2 (not revoked) gets through: every put r1 made before has reached the router too
        _wait_until_heard(r2, KEYS.gossip("r2"), b"done", gossip)
        assert {k for k, _ in gossip.got} == {KEYS.gossip("r2")}
        assert {k for k, _ in at_r1.got} <= {KEYS.gossip("r1")}  # r1 hears nobody's gossip (only its own, locally)
        for _ in range(int(WAIT_S / 0.2)):
            if KEYS.alive("agent", "r2") in tokens:
                break
            time.sleep(0.2)
        assert KEYS.alive("agent", "r2") in tokens and KEYS.alive("agent", "r1") not in tokens
        tok1.undeclare()
        tok2.undeclare()
        lv.undeclare()


def _secure_run_by_hand(out: Path, folder: Path, intruder: bool) -> None:
    """A 3-robot secure run whose agent r2 is revoked: router, world, logger and agents r0, r1 by
    hand, and (``intruder``) a process holding r2's revoked certificate, running r2's agent."""
    from tests.procs import start, stop_all

    entry = free_tcp_locator()
    scen = [str(PAPER), "--set", "ticks=40", "--set", "metrics.warmup_ticks=5", "--set", "security.tls=true",
            "--certs", str(folder)]
    net = ["--mode", "client", "--connect", "tls/" + entry[4:], "--listen-none"]
    router = start(["router", *scen, "--listen", "tls/" + entry[4:]], out / "router.log")
    procs = [router]
    try:
        wait_listening(entry, router)
        robots = ["r0", "r1", "r2"] if intruder else ["r0", "r1"]
        procs += [start(["agent", *scen, "--robot", r, *net], out / f"agent-{r}.log") for r in robots]
        logger = start(["logger", *scen, "--out", str(out), *net], out / "logger.log")
        world = start(["world", *scen, *net, "--wait-logger"], out / "world.log")
        procs += [logger, world]
        assert world.wait(timeout=300) == 0, (out / "world.log").read_text()[-2000:]
        assert logger.wait(timeout=120) == 0, (out / "logger.log").read_text()[-2000:]
        for p in procs[1:3]:
            assert p.wait(timeout=60) == 0
    finally:
        stop_all(procs)


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_a_revoked_agent_changes_no_other_agents_estimates(tmp_path: Path) -> None:
    folder = tmp_path / "certs"
    issue_run(folder, ["r0", "r1", "r2"], "test")
    revoke(folder, "agent", "r2")
    outs = {}
    for name, intruder in (("without", False), ("with", True)):
        outs[name] = tmp_path / name
        outs[name].mkdir()
        _secure_run_by_hand(outs[name], folder, intruder)
    rows = (outs["with"] / "estimates.csv").read_text()
    assert rows == (outs["without"] / "estimates.csv").read_text()
    assert len(rows.splitlines()) > 40 and ",r2," not in rows  # nobody heard r2: no estimate of it
    assert (outs["with"] / "ap_estimates.csv").read_text() == (outs["without"] / "ap_estimates.csv").read_text()
