"""``swarm status``: the live processes of a run behind one endpoint, from liveliness and each
process's status queryable. Real processes, real zenoh."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.swarm.conftest import PAPER

pytestmark = pytest.mark.serial  # real zenoh sessions on loopback ports: not beside other tests

EXPECTED = {("world", "w0"), ("logger", "l0"), ("agent", "r0"), ("agent", "r1"), ("agent", "r2")}


def _status(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "swarm.cli", "status", *args], capture_output=True,
                          text=True, timeout=60, check=False)


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_status_lists_every_live_process_with_host_and_tick(tmp_path: Path) -> None:
    out = tmp_path / "st"
    run = subprocess.Popen([sys.executable, "-m", "swarm.cli", "run", str(PAPER), "--out", str(out), "--quiet",
                            "--set", "ticks=100000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        nodes: list[dict[str, object]] = []
        while time.monotonic() - t0 < 120:  # until every process is up and ticking
            assert run.poll() is None, run.communicate()
            if (out / "endpoint").exists():
                res = _status("--connect", (out / "endpoint").read_text().strip(), str(PAPER), "--json")
                nodes = json.loads(res.stdout) if res.returncode == 0 else []
                if {(n["role"], n["ident"]) for n in nodes} == EXPECTED and all(
                        n["alive"] and isinstance(n["tick"], int) and n["tick"] > 0 for n in nodes):
                    break
            time.sleep(0.5)
        assert {(n["role"], n["ident"]) for n in nodes} == EXPECTED
        assert all(n["alive"] and n["host"] != "?" and isinstance(n["pid"], int) for n in nodes)
        # without a scenario: every namespace behind the endpoint, as a table
        res = _status("--connect", (out / "endpoint").read_text().strip())
        assert res.returncode == 0 and "swarm/paper-3robots" in res.stdout and "logger" in res.stdout
    finally:
        run.send_signal(signal.SIGINT)
        run.communicate(timeout=60)


def test_status_of_an_endpoint_nobody_listens_on_exits_1_naming_it() -> None:
    res = _status("--connect", "tcp/127.0.0.1:9")
    assert res.returncode == 1 and "tcp/127.0.0.1:9" in res.stderr and "Traceback" not in res.stderr
