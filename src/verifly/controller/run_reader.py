"""A finished run read back: its events, the obstacles over time, its story; and the
trajectory file's format (the controller's telemetry in the simulator's JSON lines).

Reads only what the controller recorded (events and telemetry); never influences the
flight. `result.py`, which writes the run's result, turns it into the summary,
`figure.py` into the mission figure; the clearance a summary claims is the audit's
(`audit.py`), measured against the whole scene.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from verifly.jsondata import JsonObject
from verifly.world import Box, Vec3

Sample = tuple[float, Vec3, Vec3]  # (sim time stamp, NED position, NED velocity)


def write_trajectory(path: Path, samples: Iterable[Sample], vehicle: str = "SimpleFlight") -> Path:
    """The controller's telemetry as JSON lines, in the simulator's trajectory format."""
    with path.open("w", encoding="utf-8") as f:
        for t, pos, vel in samples:
            f.write(
                json.dumps(
                    {
                        "t": round(t, 6),
                        "vehicle": vehicle,
                        "pos": [round(v, 6) for v in pos],
                        "vel": [round(v, 6) for v in vel],
                    }
                )
                + "\n"
            )
    return path


def read_events(path: Path) -> list[JsonObject]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


@dataclass
class ObstacleTrack:
    """One obstacle over the mission: its box, when it was seen and whether it went away."""

    name: str
    box: Box
    appeared: float | None = None  # sim stamp; None = there from the start
    removed: float | None = None
    appeared_rel: float | None = None  # seconds after take-off, for labels


@dataclass
class MissionPicture:
    """Everything the figure shows, rebuilt from the event log."""

    obstacles: list[ObstacleTrack] = field(default_factory=list)
    paths: list[tuple[str, list[tuple[int, int, int]]]] = field(default_factory=list)
    stops: list[tuple[tuple[int, int, int], str]] = field(default_factory=list)
    collisions: list[Vec3] = field(default_factory=list)


def picture_from_events(events: Sequence[JsonObject]) -> MissionPicture:
    pic = MissionPicture()
    live: dict[str, ObstacleTrack] = {}
    zero = next((e.get("sim_stamp") for e in events if e["kind"] == "takeoff"), None)

    def rel(stamp: float | None) -> float | None:
        return None if stamp is None or zero is None else stamp - zero

    for e in events:
        kind = e["kind"]
        if kind == "discovered":
            for o in e["objects"]:
                track = ObstacleTrack(o["name"], Box(o["min"], o["max"]))
                live[o["name"]] = track
                pic.obstacles.append(track)
        elif kind == "world":
            action, name = e["action"], e["name"]
            stamp = e.get("sim_stamp")
            if action in ("added", "moved"):
                old = live.get(name)
                if old is not None and action == "moved":
                    old.removed = stamp
                track = ObstacleTrack(
                    name, Box(e["box"]["min"], e["box"]["max"]), stamp, appeared_rel=e.get("sim_t")
                )
                live[name] = track
                pic.obstacles.append(track)
            elif action == "removed" and name in live:
                live.pop(name).removed = stamp
        elif kind == "plan" and e.get("path"):
            pic.paths.append(("first plan", e["path"]))
        elif kind == "replan":
            t = e.get("sim_t")
            label = f"replan {len(pic.paths)} from {tuple(e['start'])}" + (
                f" at t={t:.1f} s" if t is not None else ""
            )
            pic.paths.append((label, e["path"]))
        elif kind == "blocked":
            pic.stops.append((tuple(e["at"]), "stopped: path blocked"))
        elif kind == "collision":
            pic.collisions.append(tuple(e["position"]))
    return pic


def story_from_events(events: Sequence[JsonObject], limit: int = 12) -> list[str]:
    """A short timeline of the mission for the figure: what a person needs to follow it."""
    out: list[str] = []

    def at(e: JsonObject) -> str:
        t = e.get("sim_t")
        return f"{t:6.1f} s" if t is not None else "   -    "

    steps = 0
    for e in events:
        k = e["kind"]
        if k == "plan" and e.get("reachable"):
            out.append(f"{at(e)}  first plan: {e['length']} moves")
        elif k == "takeoff":
            out.append(f"{at(e)}  take-off")
        elif k == "world" and e["action"] != "ignored":
            verb = {"added": "appeared", "moved": "moved", "removed": "went away"}[e["action"]]
            where = f" (drone at {tuple(e['drone_at'])})" if e.get("drone_at") else ""
            out.append(f"{at(e)}  {e['name']} {verb}{where}")
        elif k == "blocked":
            out.append(f"{at(e)}  path blocked: hover at {tuple(e['at'])}, re-plan")
        elif k == "check" and e["ok"]:
            out.append(f"{at(e)}  check: rest of path still possible")
        elif k == "replan":
            top = max(p[2] for p in e["path"])
            out.append(
                f"{at(e)}  replan: {e['length']} moves from {tuple(e['start'])}, up to z={top}"
            )
        elif k == "hold":
            out.append(f"{at(e)}  no path: holding at {tuple(e['start'])}")
        elif k == "resume":
            out.append(f"{at(e)}  path free again: resume")
        elif k == "collision":
            out.append(f"{at(e)}  COLLISION with {e['object']}")
        elif k == "step":
            steps += 1
        elif k == "stop":
            reason = "goal reached" if e["reason"] == "goal" else e["reason"]
            out.append(f"{at(e)}  {reason}")
    if len(out) > limit:  # keep the start and the end, say what was left out
        out = (
            out[: limit // 2]
            + [f"   ...    ({len(out) - limit + 1} more in events.jsonl)"]
            + out[-(limit - limit // 2 - 1) :]
        )
    return out
