"""An agent's checkpoint: an append-only JSON-lines journal it writes as it goes.

One line per tick the agent handled, written before that tick's gossip leaves (so the last ``seq``
in the file is never below one a peer has seen), and one whenever a refit changed the kernel
hyperparameters::

    {"sense": {...sense message...}, "seq": 12}   a sample learnt, and the gossip seq after it
    {"seq": 13}                                   a tick estimated without a new sample
    {"hyper": {"ap0": [signal_var, length, noise_var, model]}}   model: the residual model's index

Appending a line is one ``write`` (:mod:`swarm.jsonl`), so a SIGKILL loses at most the line being
written: :func:`load` skips a torn last line and counts it. A new process resumes from
:func:`load`'s :class:`Checkpoint` (see :meth:`agents.core.AgentCore.restore`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from agents.estimation.gp import Hyper
from swarm.errors import MessageError
from swarm.jsonl import JsonLines, read_records
from swarm.messages import Sense, decode, encode


@dataclass(frozen=True)
class Checkpoint:
    senses: list[Sense] = field(default_factory=list)
    seq: int = 0
    hyper: dict[str, Hyper] = field(default_factory=dict)
    models: dict[str, int] = field(default_factory=dict)  # the residual model of each ``hyper``
    torn: int = 0  # lines that did not parse (a write cut short by a kill)

    @property
    def last_tick(self) -> int:
        return max((s.tick for s in self.senses), default=-1)


def load(path: str | Path) -> Checkpoint | None:
    """The checkpoint in ``path``, or None when there is none (no file, or an empty one)."""
    p = Path(path)
    if not p.exists() or p.stat().st_size == 0:
        return None
    records, torn = read_records(p)
    senses: list[Sense] = []
    seq = 0
    hyper: dict[str, Hyper] = {}
    models: dict[str, int] = {}
    for rec in records:
        try:
            if "sense" in rec:
                senses.append(decode(json.dumps(rec["sense"]), Sense))
            if "hyper" in rec:
                hyper.update({ap: Hyper(*map(float, h[:3])) for ap, h in rec["hyper"].items()})
                # older journals have no model index: the first model
                models.update({ap: int(h[3]) if len(h) > 3 else 0 for ap, h in rec["hyper"].items()})
            seq = max(seq, int(rec.get("seq", 0)))
        except (ValueError, TypeError, KeyError, AttributeError, MessageError):
            torn += 1
    return Checkpoint(senses, seq, hyper, models, torn)


class Journal:
    """The writing side: one line per call (see :class:`swarm.jsonl.JsonLines`)."""

    def __init__(self, path: str | Path) -> None:
        self._lines = JsonLines(path)
        self._hyper: dict[str, tuple[Hyper, int]] = {}

    def tick(self, sense: Sense | None, seq: int) -> None:
        # the sense as the wire encodes it (one line a tick, the agent's hot path)
        head = b'{"sense":' + encode(sense) + b"," if sense is not None else b"{"
        self._lines.write_line(head + b'"seq":%d}\n' % seq)

    def hyper(self, hyper: dict[str, Hyper], models: dict[str, int]) -> None:
        """Write the hyperparameters (and residual model) when a refit changed them."""
        now = {ap: (h, models.get(ap, 0)) for ap, h in hyper.items()}
        changed = {ap: hm for ap, hm in now.items() if self._hyper.get(ap) != hm}
        if changed:
            self._hyper.update(changed)
            self._lines.write({"hyper": {ap: [h.signal_var, h.length, h.noise_var, m]
                                         for ap, (h, m) in changed.items()}})

    def close(self) -> None:
        self._lines.close()
