"""Trajectory records: what each vehicle did, for the controller's report.

Format: JSON lines, one object per sample, in simulated-time order:

    {"t": 12.35, "ns": 12350000000, "vehicle": "SimpleFlight", "pos": [x, y, z], "vel": [...]}

`t` is simulated seconds since the simulator started (rounded, for reading), `ns` the
same instant exactly, in the integer nanoseconds of the API's time stamps (compare
those, never `t`, for order); `pos` and `vel` are metres and m/s
in the vehicle's API frame (NED, relative to its own start, as `getMultirotorState`
reports them). A sample is written every `record_interval` of simulated time and whenever
a command starts, ends or a collision happens, so the turning points are exact. Lines with
`"event"` instead of `"pos"` mark those happenings (`command`, `done`, `collision`,
`scene`) and are skipped by `read_trajectory`. The file opens with one `vehicle` line per
vehicle (its `start` in world NED metres: its API frame's origin) and one `scene` line
per object held (`action` `initial`, `min` and `max` in world NED metres); each later
`scene` line (`spawn`, `move`, `destroy`) carries the new corners, so the file alone
says what the simulator held at every instant (`read_scene`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import IO

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class TrajectorySample:
    """One recorded state of one vehicle."""

    t: float
    vehicle: str
    pos: Vec3
    vel: Vec3
    ns: int | None = None  # the exact instant, in the API's integer nanoseconds


class TrajectoryRecorder:
    """Keeps samples in memory and, given a path, appends them as JSON lines."""

    def __init__(self, path: str | Path | None = None, keep: bool = True) -> None:
        self.path = Path(path) if path is not None else None
        self._file: IO[str] | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # Line-buffered: a reader in the same process (the flight's audit, while the
            # simulator still runs) sees every whole line written so far.
            self._file = self.path.open("w", encoding="utf-8", buffering=1)
        self._keep = keep
        self.samples: dict[str, list[TrajectorySample]] = {}
        self.events: list[dict[str, object]] = []

    def sample(self, t: float, vehicle: str, pos: Vec3, vel: Vec3, ns: int | None = None) -> None:
        s = TrajectorySample(round(t, 6), vehicle, _r(pos), _r(vel), ns)
        if self._keep:
            self.samples.setdefault(vehicle, []).append(s)
        obj: dict[str, object] = {"t": s.t}
        if ns is not None:
            obj["ns"] = ns
        self._write({**obj, "vehicle": vehicle, "pos": list(s.pos), "vel": list(s.vel)})

    def event(self, t: float, kind: str, ns: int | None = None, **data: object) -> None:
        obj = {"t": round(t, 6), **({} if ns is None else {"ns": ns}), "event": kind, **data}
        if self._keep:
            self.events.append(obj)
        self._write(obj)

    def _write(self, obj: dict[str, object]) -> None:
        if self._file is not None:
            self._file.write(json.dumps(obj) + "\n")

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def _r(v: Vec3) -> Vec3:
    return (round(v[0], 6), round(v[1], 6), round(v[2], 6))


def read_trajectory(path: str | Path) -> dict[str, list[TrajectorySample]]:
    """Samples per vehicle from a trajectory file, in time order; event lines skipped."""
    out: dict[str, list[TrajectorySample]] = {}
    with Path(path).open(encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            obj = json.loads(line)
            if "pos" not in obj:
                continue
            ns = obj.get("ns")
            s = TrajectorySample(
                float(obj["t"]),
                str(obj["vehicle"]),
                tuple(obj["pos"]),
                tuple(obj["vel"]),
                None if ns is None else int(ns),
            )
            out.setdefault(s.vehicle, []).append(s)
    return out
