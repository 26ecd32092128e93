"""Run-folder files: canonical order, and the inbox's pulled channels."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from swarm.inbox import Inbox
from swarm.keys import KeySpace
from swarm.messages import Cmd, encode
from swarm.runfiles import canonicalize


def test_canonical_order_is_numeric_and_drops_exact_duplicates(tmp_path: Path) -> None:
    f = tmp_path / "estimates.csv"
    f.write_text("tick,observer,target,x,y,cov_xx,cov_xy,cov_yy\n"
                 "10,r2,r1,0,0,1,0,1\n2,r10,r1,0,0,1,0,1\n2,r2,r10,0,0,1,0,1\n2,r2,r1,0,0,1,0,1\n"
                 "10,r2,r1,0,0,1,0,1\n")
    assert canonicalize(f) == 4
    ticks_pairs = [tuple(line.split(",")[:3]) for line in f.read_text().splitlines()[1:]]
    assert ticks_pairs == [("2", "r2", "r1"), ("2", "r2", "r10"), ("2", "r10", "r1"), ("10", "r2", "r1")]
    ap = tmp_path / "ap_estimates.csv"
    ap.write_text("tick,robot,ap,x,y,var,cov_xx,cov_xy,cov_yy\n1,r0,b,0,0,1,1,0,1\n1,r0,a,0,0,1,1,0,1\n")
    canonicalize(ap)
    assert [line.split(",")[2] for line in ap.read_text().splitlines()[1:]] == ["a", "b"]


@pytest.mark.parametrize("ap_ids", [("a", "b", "c"), ("ap-2", "ap-10", "x")])
def test_external_sort_in_chunks_equals_sorting_in_memory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         ap_ids: tuple[str, ...]) -> None:
    """Many sorted runs merged: the same rows, duplicates across chunks dropped, torn rows out."""
    import swarm.runfiles as runfiles

    rng = random.Random(4)
    rows = [f"{t},r{r},{a},{t * 0.5},0,1,1,0,1" for t in range(40) for r in (0, 3, 12) for a in ap_ids]
    lines = rows + rng.sample(rows, 30) + ["7,r3", "x,r1,a,0,0,1,1,0,1"]  # re-sent rows, torn rows
    rng.shuffle(lines)
    f = tmp_path / "ap_estimates.csv"
    f.write_text("tick,robot,ap,x,y,var,cov_xx,cov_xy,cov_yy\n" + "\n".join(lines) + "\n")
    monkeypatch.setattr(runfiles, "CANON_CHUNK_ROWS", 17)
    assert canonicalize(f) == len(rows)
    got = f.read_text().splitlines()[1:]
    # ticks and robots as numbers, the AP id as text (as in memory)
    assert got == sorted(rows, key=lambda r: (int(r.split(",")[0]), int(r.split(",")[1][1:]), r.split(",")[2]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ap_estimates.csv"]  # no run files left


def test_a_restarted_logger_appends_and_the_torn_row_is_dropped(tmp_path: Path) -> None:
    from swarm.messages import Pose, Truth
    from swarm.runfiles import CsvSet

    def truth(tick: int) -> Truth:
        return Truth(v=1, tick=tick, t=0.0, robots={"r0": Pose(x=1.0, y=2.0, theta=0.0)}, access_points={})

    first = CsvSet(tmp_path)
    first.truth(truth(0))
    first.truth(truth(1))
    first.flush()  # then the logger is killed in the middle of a row
    with (tmp_path / "truth.csv").open("a") as f:
        f.write("2,r0,1.0")
    again = CsvSet(tmp_path, append=True)
    again.truth(truth(3))
    again.close()
    lines = (tmp_path / "truth.csv").read_text().splitlines()
    assert lines == ["tick,robot,x,y,theta", "0,r0,1.0,2.0,0.0", "1,r0,1.0,2.0,0.0", "3,r0,1.0,2.0,0.0"]


class _Sample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key

        class _P:
            def to_bytes(self) -> bytes:
                return payload

        self.payload = _P()


class _Fifo:
    """A stand-in for a zenoh FIFO handler: ``try_recv`` until empty."""

    def __init__(self, samples: list[_Sample]) -> None:
        self.samples = samples

    def try_recv(self) -> _Sample | None:
        return self.samples.pop(0) if self.samples else None


def test_pulled_channel_keeps_each_keys_newest_and_validates_it() -> None:
    keys = KeySpace("t")

    def cmd(robot: str, tick: int) -> _Sample:
        return _Sample(keys.cmd(robot), encode(Cmd(v=1, robot=robot, tick=tick, linear=0.0, angular=0.0)))

    inbox = Inbox(keys)
    inbox.pull("cmd", _Fifo([cmd("r0", 1), cmd("r1", 1), cmd("r0", 2), _Sample(keys.cmd("r1"), b"{bad"),
                             cmd("r0", 3)]), latest_only=True)
    got = inbox.take_ready(100)
    assert [(m.robot, m.tick) for _, m in got] == [("r0", 3)]  # r1's newest is the bad one: rejected
    assert inbox.superseded == 3 and inbox.rejected_total == 1
    every = Inbox(keys)
    every.pull("cmd", _Fifo([cmd("r0", 1), cmd("r0", 2)]))
    assert [m.tick for _, m in every.take_ready(100)] == [1, 2]  # lockstep: all of them, in order


def test_callback_queue_is_bounded_and_counts_what_it_refuses() -> None:
    keys = KeySpace("t")
    inbox = Inbox(keys, maxsize=2)
    on_cmd = inbox.callback("cmd")
    for tick in range(5):
        on_cmd(_Sample(keys.cmd("r0"), encode(Cmd(v=1, robot="r0", tick=tick, linear=0.0, angular=0.0))))
    assert inbox.pending == 2 and inbox.rejected["overflow"] == 3
    first = inbox.take(timeout=1.0)
    assert first is not None and first[1].tick == 0  # in order, the first ones kept
    assert [m.tick for _, m in inbox.take_ready(100)] == [1] and inbox.take(timeout=0.0) is None
    unbounded = Inbox(keys, maxsize=0)  # the logger's: never refuses
    for tick in range(5):
        unbounded.callback("cmd")(_Sample(keys.cmd("r0"), encode(Cmd(v=1, robot="r0", tick=tick, linear=0.0,
                                                                      angular=0.0))))
    assert unbounded.pending == 5 and not unbounded.rejected


def test_two_sessions_speaking_for_one_robot_are_counted(monkeypatch) -> None:
    import swarm.inbox as inbox_mod
    from swarm.inbox import SOURCE_WINDOW_S, Raw
    from swarm.messages import Gossip, Pose

    keys = KeySpace("t")
    now = [100.0]
    monkeypatch.setattr(inbox_mod.time, "monotonic", lambda: now[0])

    def gossip(seq: int, source: bytes | None) -> Raw:
        g = Gossip(v=1, robot="r1", seq=seq, tick=seq, ap={}, pose=Pose(x=0.0, y=0.0, theta=0.0), frame_heading=0.0)
        return Raw("gossip", keys.gossip("r1"), encode(g), source)

    inbox = Inbox(keys)
    assert inbox.validate(gossip(1, b"aaa")) is not None
    assert inbox.validate(gossip(2, b"aaa")) is not None and not inbox.second_sources
    assert inbox.validate(gossip(3, b"bbb")) is not None  # kept: nothing says which one is real
    assert inbox.validate(gossip(4, None)) is not None  # no session id at all is another source too
    assert inbox.second_sources["r1"] == 2
    now[0] += SOURCE_WINDOW_S + 1.0  # a restarted agent's new session, after a silence
    assert inbox.validate(gossip(5, b"ccc")) is not None and inbox.second_sources["r1"] == 2


def test_samples_lost_counts_published_samples_no_agent_learnt(tmp_path: Path) -> None:
    from swarm.evaluation import samples_lost

    rows = "".join(f"{t},r0,ap0,-40,0,0,0,0\n{t},r0,ap1,-41,0,0,0,0\n{t},r1,ap0,-40,0,0,0,0\n" for t in range(10))
    (tmp_path / "sense.csv").write_text("tick,robot,ap,rssi,odom_x,odom_y,odom_theta,compass\n" + rows)
    assert samples_lost(tmp_path, {"r0": 7, "r1": 10}) == 3  # one sample a tick, whatever the APs
    assert samples_lost(tmp_path, {}) is None  # no agent left its stats: unknown, not zero


def test_robot_names_of_a_recording_sort_naturally_in_chunks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import swarm.runfiles as runfiles

    f = tmp_path / "truth.csv"
    rows = [f"{t},{r},0,0,0" for t in (3, 1, 2) for r in ("tb2_10", "tb2_2", "tb2_0")]
    f.write_text("tick,robot,x,y,theta\n" + "\n".join(rows + rows[:2]) + "\n")
    monkeypatch.setattr(runfiles, "CANON_CHUNK_ROWS", 4)
    assert canonicalize(f) == 9
    got = [tuple(line.split(",")[:2]) for line in f.read_text().splitlines()[1:]]
    assert got == [(str(t), r) for t in (1, 2, 3) for r in ("tb2_0", "tb2_2", "tb2_10")]
