"""Recordings (SPEC section 6): real RSSI readings in, as the world's sense stream.

Format: CSV ``t_s,robot,x_m,y_m,theta_rad,ap,rssi_dbm[,compass_rad]``, one row per reading, in
time order; several files are one recording. The older four-column format
``seq,x_m,y_m,rssi_value`` (one robot named by the file's stem, one AP ``ap0``, no times: reading
``seq`` is at ``seq * dt``) stays readable. Ground truth: ``starts.csv``
(``robot,x_m,y_m,heading_rad``) and ``aps.csv`` (``ap,x_m,y_m[,z_m]``), world frame.

A bad row (wrong column count, non-numeric, NaN/inf, impossible RSSI, time going back) is
reported with its file and line and skipped; a file that cannot be used at all (unreadable,
unknown header, no valid row) raises :class:`DataFileError` (exit 2).

Readings become ticks of ``dt`` seconds, as a live run's samples: tick ``k`` holds a robot's
readings with ``k dt <= t < (k + 1) dt``; its sense has the odometry of the last of them and, per
AP, the mean of that AP's readings. Pure: no zenoh, no rerun.
"""

from __future__ import annotations

import csv
import functools
import logging
import math
import re
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from swarm.errors import DataFileError

if TYPE_CHECKING:
    from swarm.scenario import Scenario

log = logging.getLogger("recording")

Array = NDArray[np.float64]
COLUMNS = ("t_s", "robot", "x_m", "y_m", "theta_rad", "ap", "rssi_dbm")
OPTIONAL = ("compass_rad",)
OLD_COLUMNS = ("seq", "x_m", "y_m", "rssi_value")
OLD_AP = "ap0"
STARTS_COLUMNS = ("robot", "x_m", "y_m", "heading_rad")
STARTS_OLD_COLUMNS = ("robot", "x", "y", "heading")  # the first replay's --starts files
APS_COLUMNS = ("ap", "x_m", "y_m")
# dB-like values: real dBm, or the lab data shifted to positive numbers (its README)
RSSI_RANGE = (-150.0, 150.0)
MIN_READINGS = 3  # a file with fewer valid rows is not a trajectory
TICK_EPS = 1e-9  # a reading at exactly k dt belongs to tick k despite the float division


@dataclass(frozen=True)
class Reading:
    t: float
    robot: str
    pose: tuple[float, float, float]  # odometry in the robot's own start frame
    ap: str
    rssi: float
    compass: float | None


@dataclass(frozen=True)
class TickSense:
    """One robot's readings of one tick, as the world's ``sense`` would carry them."""

    tick: int
    robot: str
    t: float
    pose: tuple[float, float, float]
    compass: float | None
    rssi: dict[str, float]


@dataclass(frozen=True)
class Recording:
    readings: tuple[Reading, ...]  # every valid reading, by time (stable: file order within a time)
    warnings: tuple[str, ...]

    @property
    def robots(self) -> list[str]:
        return sorted({r.robot for r in self.readings}, key=_natural)

    @property
    def ap_ids(self) -> list[str]:
        return sorted({r.ap for r in self.readings}, key=_natural)

    @property
    def has_compass(self) -> bool:
        return any(r.compass is not None for r in self.readings)

    @property
    def duration(self) -> float:
        return max(r.t for r in self.readings)

    def ticks(self, dt: float) -> int:
        """How many ticks of ``dt`` seconds the recording spans."""
        return tick_of(self.duration, dt) + 1

    def senses(self, dt: float) -> list[TickSense]:
        """The readings grouped into ticks of ``dt`` s, ordered by tick, then robot."""
        groups: dict[tuple[int, str], list[Reading]] = defaultdict(list)
        for r in self.readings:
            groups[(tick_of(r.t, dt), r.robot)].append(r)
        out = []
        for (tick, robot), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], _natural(kv[0][1]))):
            per_ap: dict[str, list[float]] = defaultdict(list)
            for r in rs:
                per_ap[r.ap].append(r.rssi)
            last = rs[-1]
            out.append(TickSense(tick, robot, last.t, last.pose, last.compass,
                                 {ap: float(np.mean(v)) for ap, v in sorted(per_ap.items())}))
        return out


def tick_of(t: float, dt: float) -> int:
    return math.floor(t / dt + TICK_EPS)


def _natural(s: str) -> tuple[object, ...]:
    """``r2`` before ``r10``: digits compare as numbers."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", s))


def read_recording(paths: Sequence[Path | str], dt: float = 1.0) -> Recording:
    """Every file of one recording; ``dt`` spaces the old format's readings in time."""
    if not paths:
        raise DataFileError("recording: expected at least one file, got none")
    readings: list[Reading] = []
    warnings: list[str] = []
    for p in map(Path, paths):
        rs, ws = _read_file(p, dt)
        readings += rs
        warnings += ws
    readings.sort(key=lambda r: r.t)  # stable: same-time readings keep their file order
    return Recording(tuple(readings), tuple(warnings))


def _lines(path: Path) -> list[list[str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataFileError(f"{path}: expected a readable CSV file, got {exc.strerror or exc}") from exc
    except UnicodeDecodeError:
        raise DataFileError(f"{path}: expected UTF-8 text, got undecodable bytes") from None
    return list(csv.reader(text.splitlines()))


def _finite(row: Sequence[str], idx: Iterable[int]) -> list[float]:
    vals = [float(row[i]) for i in idx]
    if not all(math.isfinite(v) for v in vals):
        raise ValueError("expected finite numbers, got NaN or inf")
    return vals


def _check_rssi(r: float) -> None:
    if not RSSI_RANGE[0] <= r <= RSSI_RANGE[1]:
        raise ValueError(f"expected RSSI in {list(RSSI_RANGE)}, got {r}")


def _read_file(path: Path, dt: float) -> tuple[list[Reading], list[str]]:
    rows = _lines(path)
    header = tuple(c.strip() for c in rows[0]) if rows else ()
    if header == OLD_COLUMNS:
        parse = _old_row(path.stem, dt)
    elif header[: len(COLUMNS)] == COLUMNS and header[len(COLUMNS):] in ((), OPTIONAL):
        parse = _new_row(len(header) > len(COLUMNS))
    else:
        got = ",".join(header) if rows else "nothing"
        raise DataFileError(f"{path}: expected header {','.join(COLUMNS)}[,compass_rad] "
                            f"or {','.join(OLD_COLUMNS)}, got {got}")
    out: list[Reading] = []
    warnings: list[str] = []
    last_t: dict[str, float] = {}
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            if len(row) != len(header):
                raise ValueError(f"expected {len(header)} columns, got {len(row)}")
            r = parse(row)
            if r.t < last_t.get(r.robot, -math.inf):
                raise ValueError(f"expected time >= {last_t[r.robot]} (time order), got {r.t}")
        except ValueError as exc:
            warnings.append(f"{path.name}:{lineno}: skipped ({exc})")
            continue
        last_t[r.robot] = r.t
        out.append(r)
    if len(out) < MIN_READINGS:
        raise DataFileError(f"{path}: expected at least {MIN_READINGS} valid rows, got {len(out)}")
    return out, warnings


def _new_row(with_compass: bool) -> Callable[[Sequence[str]], Reading]:  # a closure over the header
    def parse(row: Sequence[str]) -> Reading:
        t, x, y, th, rssi = _finite(row, (0, 2, 3, 4, 6))
        robot, ap = row[1].strip(), row[5].strip()
        if not robot or not ap:
            raise ValueError("expected non-empty robot and ap ids, got an empty one")
        if t < 0:
            raise ValueError(f"expected t_s >= 0, got {t}")
        _check_rssi(rssi)
        compass = _finite(row, (7,))[0] if with_compass else None
        return Reading(t, robot, (x, y, th), ap, rssi, compass)

    return parse


def _old_row(robot: str, dt: float) -> Callable[[Sequence[str]], Reading]:
    def parse(row: Sequence[str]) -> Reading:
        seq, x, y, rssi = _finite(row, (0, 1, 2, 3))
        _check_rssi(rssi)
        if seq < 0:
            raise ValueError(f"expected seq >= 0, got {seq}")
        return Reading(seq * dt, robot, (x, y, 0.0), OLD_AP, rssi, None)

    return parse


def read_starts(path: Path | str) -> dict[str, tuple[float, float, float]]:
    """``robot -> (x, y, heading)`` in the common frame (also the old ``robot,x,y,heading``)."""
    return {k: (v[0], v[1], v[2]) for k, v in _read_table(Path(path), (STARTS_COLUMNS, STARTS_OLD_COLUMNS)).items()}


def read_aps(path: Path | str) -> dict[str, tuple[float, float]]:
    """``ap -> (x, y)`` in the common frame (a ``z_m`` column is allowed and ignored)."""
    return {k: (v[0], v[1]) for k, v in _read_table(Path(path), (APS_COLUMNS,)).items()}


def _read_table(path: Path, headers: tuple[tuple[str, ...], ...]) -> dict[str, list[float]]:
    rows = _lines(path)
    header = tuple(c.strip() for c in rows[0]) if rows else ()
    cols = next((h for h in headers if header[: len(h)] == h), None)
    if cols is None:
        raise DataFileError(f"{path}: expected header {' or '.join(','.join(h) for h in headers)}, "
                            f"got {','.join(header) or 'nothing'}")
    out: dict[str, list[float]] = {}
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            if len(row) != len(header):
                raise ValueError(f"expected {len(header)} columns, got {len(row)}")
            out[row[0].strip()] = _finite(row, range(1, len(cols)))
        except ValueError as exc:
            raise DataFileError(f"{path}:{lineno}: expected {','.join(cols)}, got {','.join(row)} ({exc})") from None
    if not out:
        raise DataFileError(f"{path}: expected at least one row, got none")
    return out


# ----------------------------------------------------------------------------- runtime


def runtime_ids(robots: Sequence[str]) -> dict[str, str]:
    """Recording robot name -> runtime id ``rK`` (natural order of the names, as :attr:`Recording.robots`)."""
    return {name: f"r{k}" for k, name in enumerate(robots)}


@functools.lru_cache(maxsize=8)  # every process of a run, and its fault schedule, read it once
def _cached(files: tuple[str, ...], dt: float) -> Recording:
    return read_recording(list(files), dt)


def load_recorded(sc: Scenario) -> Recording:
    """The recording a resolved scenario names (``world.recording``)."""
    rec = sc.world.recording
    if rec is None:
        raise DataFileError("world.recording: expected a recording, got none")
    return _cached(tuple(rec.files), sc.dt)


def recorded_scenario(sc: Scenario, base_dir: Path | None = None) -> Scenario:
    """``sc`` with its ``world.recording`` applied: paths made absolute (from ``base_dir``), the
    robots, APs (positions from ``aps`` when given) and ticks taken from the recording, and the
    ``recorded`` behaviour (nobody steers a played recording)."""
    from swarm.scenario import Scenario  # the schema imports this module lazily: no cycle

    cfg = sc.world.recording
    assert cfg is not None
    base = base_dir or Path.cwd()

    def absolute(p: str) -> str:
        return str((base / p).resolve()) if not Path(p).is_absolute() else p

    files = [absolute(f) for f in cfg.files]
    starts = absolute(cfg.starts) if cfg.starts else None
    aps_file = absolute(cfg.aps) if cfg.aps else None
    rec = _cached(tuple(files), sc.dt)
    for w in rec.warnings:
        log.warning("recording: %s", w)
    aps = read_aps(aps_file) if aps_file else {}
    if starts:
        missing = sorted(set(rec.robots) - set(read_starts(starts)), key=_natural)
        if missing:
            raise DataFileError(f"{starts}: expected a start for every robot of the recording, got none for {missing}")
    data = sc.model_dump(mode="json", by_alias=True)
    data["robots"] = {**data["robots"], "count": len(rec.robots), "start": "random"}
    data["access_points"] = [{"id": a, "position": list(aps.get(a, (0.0, 0.0)))} for a in rec.ap_ids]
    data["ticks"] = rec.ticks(sc.dt)
    data["metrics"] = {**data["metrics"], "warmup_ticks": min(sc.metrics.warmup_ticks, data["ticks"] - 1)}
    data["agent"] = {**data["agent"], "behavior": "recorded"}
    data["world"] = {"recording": {"files": files, "starts": starts, "aps": aps_file}}
    try:
        return Scenario.model_validate(data)
    except ValueError as exc:
        raise DataFileError(f"world.recording: expected robots and APs a scenario can hold, got {exc}") from None


@functools.lru_cache(maxsize=8)
def _schedule(files: tuple[str, ...], dt: float) -> frozenset[tuple[str, int]]:
    ids = runtime_ids(_cached(files, dt).robots)
    return frozenset((ids[s.robot], s.tick) for s in _cached(files, dt).senses(dt))


def recorded_at(sc: Scenario, robot: str, tick: int) -> bool:
    """Whether runtime robot ``robot`` has a reading in ``tick`` (always, without a recording)."""
    rec = sc.world.recording
    return rec is None or (robot, tick) in _schedule(tuple(rec.files), sc.dt)


def recorded_starts(sc: Scenario) -> dict[str, tuple[float, float, float]] | None:
    """Runtime robot id -> its start frame in the common frame (``starts``), None when unknown.
    The frame, not the first pose: a recording's odometry heading need not start at 0 (the BLE
    tracks' frames have the floor's axes and their headings are the beacon's)."""
    rec = sc.world.recording
    if rec is None or rec.starts is None:
        return None
    table = read_starts(rec.starts)
    return {rid: table[name] for name, rid in runtime_ids(load_recorded(sc).robots).items()}
