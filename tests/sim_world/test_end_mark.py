"""The world's wait for the logger after the end mark (``_wait_logger_drained``), on a fake clock:
a logger whose session dropped gets the end mark again when it comes back; one that drains and
leaves lets the world go; none at all costs the rejoin window, never the drain limit."""

from __future__ import annotations

import threading
from collections.abc import Callable

from sim_world.process import END_RESEND_S, LOGGER_POLL_S, _wait_logger_drained


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


class _Alive:
    """The logger's liveliness as a function of the fake time."""

    def __init__(self, clock: _Clock, here: Callable[[float], bool]) -> None:
        self.clock, self.here = clock, here

    def alive(self, role: str) -> frozenset[str]:
        return frozenset({"l0"}) if role == "logger" and self.here(self.clock.t) else frozenset()


def _run(here: Callable[[float], bool], rejoin_s: float = 10.0, limit_s: float = 600.0) -> tuple[list[float], float]:
    clock = _Clock()
    sent: list[float] = []
    resent = _wait_logger_drained(_Alive(clock, here), threading.Event(), limit_s, lambda: sent.append(clock.t),  # type: ignore[arg-type]  # a fake Liveliness
                                  rejoin_s=rejoin_s, clock=clock.now, sleep=clock.sleep)
    assert resent == len(sent)
    # the mark again every END_RESEND_S (to one poll), from END_RESEND_S after the first
    assert all(END_RESEND_S <= b - a <= END_RESEND_S + 1.5 * LOGGER_POLL_S for a, b in zip([0.0, *sent], sent, strict=False))
    return sent, clock.t


def test_a_logger_that_drains_and_leaves_lets_the_world_go() -> None:
    sent, left = _run(lambda t: t < 2.0)
    assert 2.0 <= left <= 2.0 + 2 * LOGGER_POLL_S  # at once after it left
    assert len(sent) >= 3  # meanwhile the mark again (harmless: the logger has it already)


def test_a_logger_back_after_its_session_dropped_gets_the_mark_again() -> None:
    # not there at the end mark (its session dropped), back after 1.3 s, drained by 4 s
    sent, left = _run(lambda t: 1.3 <= t < 4.0)
    assert any(1.3 <= t for t in sent)  # a mark it can hear, after it came back
    assert 4.0 <= left <= 4.0 + 2 * LOGGER_POLL_S


def test_no_logger_costs_the_rejoin_window_only() -> None:
    sent, left = _run(lambda t: False, rejoin_s=3.0)
    assert 3.0 <= left <= 3.0 + 2 * LOGGER_POLL_S and len(sent) >= 5


def test_a_logger_still_draining_at_the_limit_is_left() -> None:
    _, left = _run(lambda t: True, limit_s=20.0)
    assert 20.0 <= left <= 20.0 + 2 * LOGGER_POLL_S
