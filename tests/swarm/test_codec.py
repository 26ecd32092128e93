"""The msgspec codec (swarm/messages.py) accepts and rejects exactly what the strict pydantic models
it replaced did (tests/swarm/pydantic_messages.py, the oracle), on valid messages of every kind
with one field at a time replaced by a hostile value (the fuzz test's kinds: types, NaN, sizes,
versions, ids), and decodes accepted payloads to the same values. One difference, on purpose:
pydantic took ``"v": true`` for version 1 (``True == 1`` in Python); the codec refuses it."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm import messages as new
from swarm.errors import MessageError
from tests.swarm import pydantic_messages as old

P = {"x": 0.5, "y": -0.25, "theta": 1.5}
AP = {"x": 0.1, "y": 0.2, "var": 0.01, "cov": [0.01, 0.001, 0.02]}
VALID: dict[str, dict[str, Any]] = {
    "Sense": {"v": 1, "robot": "r0", "tick": 12, "t": 0.4, "odom": P, "compass": 1.57, "rssi": {"ap0": -43.0}},
    "Truth": {"v": 1, "tick": 12, "t": 0.4, "robots": {"r0": P}, "access_points": {"ap0": {"x": 0.0, "y": 1.0}}},
    "Cmd": {"v": 1, "robot": "r0", "tick": 12, "linear": 0.1, "angular": 0.3},
    "Gossip": {"v": 1, "robot": "r0", "seq": 3, "tick": 12, "ap": {"ap0": AP}, "pose": P, "frame_heading": 0.0,
               "channel": {"ap0": {"d0": -20.0, "eta": 3.0, "info": [1.0, 0.1, 10.0]}}},
    "Estimate": {"v": 1, "robot": "r0", "tick": 12, "ap": {"ap0": AP},
                 "neighbors": {"r1": {"x": 1.0, "y": 2.0, "cov": [[0.1, 0.0], [0.0, 0.1]], "age_ticks": 0}},
                 "timing": {"hgp_ms": 0.5, "cycle_ms": 2.0}, "samples": 123},
    "MapSummary": {"v": 1, "robot": "r0", "tick": 12, "cell_m": 0.5, "aps": ["ap0", "ap1"], "x": [0.0, 0.5],
                   "y": [0.0, 0.0], "m": [[-40.0, None], [-41.5, -60.0]], "n": [[3.0, 0.0], [2.0, 1.0]]},
    "End": {"v": 1, "ticks_completed": 300},
}
HOSTILE: list[Any] = [
    "1", 1, 0, -1, 1.5, -0.0, True, False, None, 2**53, 2**53 - 1, 2**64, 1e308, -1e308, [], {}, [1, 2],
    [1.0, 2.0, 3.0], [[1.0, 0.0], [0.0, 1.0]], [1.0, 5.0, 1.0], "r0", "r12345", "../etc", "x" * 40, "ap 0",
    {"r0": P}, {"ap0": -1.0}, {"": 1.0}, {"r1": P}, [None], [[None, None]], 1e-320,
]
RAW_NUMBERS = ["NaN", "Infinity", "-Infinity", "1e999", "-1e999"]


def _paths(doc: Any, prefix: tuple[str | int, ...] = ()) -> list[tuple[str | int, ...]]:
    """Every path to a value in a JSON document (the document's own path included)."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _set(doc: Any, path: tuple[str | int, ...], value: Any) -> Any:
    if not path:
        return value
    doc = json.loads(json.dumps(doc))
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return doc


def _verdicts(kind: str, payload: bytes) -> tuple[Any, Any]:
    """What each codec makes of ``payload``: its value as builtins, or "rejected"."""
    out = []
    for codec, to_plain in ((old, lambda m: m.model_dump(mode="json")), (new, new.to_builtins)):
        try:
            out.append(json.loads(json.dumps(to_plain(codec.decode(payload, getattr(codec, kind))))))
        except MessageError:
            out.append("rejected")
    return out[0], out[1]


@pytest.mark.parametrize("kind", sorted(VALID))
def test_every_field_replaced_by_every_hostile_value_gets_the_same_verdict(kind: str) -> None:
    doc = VALID[kind]
    cases = 0
    for path in _paths(doc):
        for value in HOSTILE:
            was, now = _verdicts(kind, json.dumps(_set(doc, path, value)).encode())
            if path == ("v",) and value is True:
                assert was != "rejected" and now == "rejected"  # the one difference, stricter
            else:
                assert was == now, (kind, path, value)
            cases += 1
        if path:  # the field missing, or one more next to it
            parent = _set(doc, (), doc)
            node = parent
            for p in path[:-1]:
                node = node[p]
            if isinstance(node, dict):
                for variant in ({k: v for k, v in node.items() if k != path[-1]}, {**node, "extra": 1}):
                    was, now = _verdicts(kind, json.dumps(_set(doc, path[:-1], variant)).encode())
                    assert was == now, (kind, path, variant)
                    cases += 1
    assert cases >= 3 * len(HOSTILE)  # every field of the smallest message (End) at least


@pytest.mark.parametrize("kind", sorted(VALID))
def test_non_json_numbers_are_rejected_by_both(kind: str) -> None:
    doc = VALID[kind]
    for path in _paths(doc)[1:]:
        for raw in RAW_NUMBERS:
            text = json.dumps(_set(doc, path, "@@")).replace('"@@"', raw).encode()
            assert _verdicts(kind, text) == ("rejected", "rejected"), (kind, path, raw)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(VALID)), st.data())
def test_random_documents_get_the_same_verdict(kind: str, data: st.DataObject) -> None:
    leaves = st.one_of(st.none(), st.booleans(), st.integers(-(2**60), 2**60), st.floats(allow_nan=False),
                       st.text(max_size=8), st.sampled_from(HOSTILE))
    doc = VALID[kind]
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(_paths(doc)))
        doc = _set(doc, path, data.draw(leaves))
    was, now = _verdicts(kind, json.dumps(doc).encode())
    assert was == now or (doc["v"] is True and now == "rejected"), doc


def test_valid_documents_decode_to_the_same_values_and_encode_alike() -> None:
    for kind, doc in VALID.items():
        payload = json.dumps(doc).encode()
        was, now = _verdicts(kind, payload)
        assert was == now != "rejected", kind
        m = new.decode(payload, getattr(new, kind))
        assert json.loads(new.encode(m)) == json.loads(old.encode(old.decode(payload, getattr(old, kind))))
