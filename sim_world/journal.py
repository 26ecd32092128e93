"""The world's checkpoint: one JSON line per tick with the state that tick starts from.

The state is small (every robot's world pose and odometry; all noise is counter-based, so there
is no generator to save), and floats written by ``repr`` read back bit for bit: a restarted world
resumes at the last tick it started, publishes that tick again (agents answer a repeated tick
idempotently) and goes on exactly as the dead one would have. Pure file IO, no zenoh.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np

from sim_world.core import WorldState
from swarm.jsonl import JsonLines, read_records


def load_states(path: str | Path, keep: int) -> list[WorldState]:
    """The last ``keep`` states of a journal in tick order (empty: no journal); a torn last line
    (a kill in the middle of a write) is skipped."""
    out: deque[WorldState] = deque(maxlen=max(keep, 1))
    for rec in read_records(path)[0]:
        try:
            out.append(WorldState(int(rec["tick"]), np.array(rec["poses"], float), np.array(rec["odom"], float)))
        except (ValueError, KeyError, TypeError):
            continue
    return list(out)


class StateJournal:
    """Appends each tick's starting state, one line per tick (:class:`swarm.jsonl.JsonLines`)."""

    def __init__(self, path: str | Path) -> None:
        self._lines = JsonLines(path)

    def write(self, s: WorldState) -> None:
        self._lines.write({"tick": s.tick, "poses": s.poses.tolist(), "odom": s.odom.tolist()})

    def close(self) -> None:
        self._lines.close()
