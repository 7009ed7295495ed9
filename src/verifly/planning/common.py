"""What every planning route shares: the time-out clock, timings, grid points as NED.

Public on purpose: the routes (`path`, `schedule`, `policy`, `check`) each read the
engine's answer the same way, and none reaches into another's private names.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from verifly.engines.base import EngineResult, PrismModel
from verifly.errors import EngineError, EngineTimeout
from verifly.world import Index3, Vec3, World


@dataclass
class Clock:
    """Wall time since the planning call began, against its time-out."""

    t0: float = field(default_factory=time.perf_counter)

    def left(self, timeout: float) -> float:
        """Seconds left for the engine; EngineTimeout when none are."""
        left = timeout - (time.perf_counter() - self.t0)
        if left <= 0:
            raise EngineTimeout(f"the {timeout:g} s time-out passed before the engine started")
        return left

    def total(self) -> float:
        return time.perf_counter() - self.t0


def timings(result: EngineResult | None, generate: float, total: float) -> dict[str, float]:
    """The four timings every plan reports: generate, build, check, total (seconds)."""
    t = result.timings if result is not None else {}
    return {
        "generate": generate,
        "build": float(t.get("build", 0.0)),
        "check": float(t.get("check", 0.0)) + float(t.get("run", 0.0)),
        "total": total,
    }


def explicit_timings(t: Mapping[str, float], generate: float, total: float) -> dict[str, float]:
    """The same four timings from an explicit (numpy-built) Storm run's own keys."""
    return {
        "generate": generate + float(t.get("mask", 0.0)) + float(t.get("bfs", 0.0)),
        "build": float(t.get("build", 0.0)) + float(t.get("load", 0.0)),
        "check": float(t.get("check", 0.0))
        + float(t.get("check_lower", 0.0))
        + float(t.get("run", 0.0)),
        "total": total,
    }


def positions(model: PrismModel, run: Sequence[Mapping[str, int]]) -> list[Index3]:
    """Grid points along a run, without the repeats of non-move steps (seed's `[check]`)."""
    if model.position is None:
        raise EngineError(f"model {model.name} does not say how to read a position")
    out: list[Index3] = []
    for valuation in run:
        p = model.position(valuation)
        if not out or out[-1] != p:
            out.append(p)
    return out


def ned(world: World, p: Index3) -> Vec3:
    """A grid point as an AirSim NED position (no -0.0 in printed paths)."""
    x, y, z = world.grid_to_ned(p)
    return (x + 0.0, y + 0.0, z + 0.0)


def ned_path(world: World, path: Sequence[Index3]) -> tuple[Vec3, ...]:
    return tuple(ned(world, p) for p in path)


def blocked_ends(world: World, start: Index3, goal: Index3) -> str:
    """'' when start and goal are free, else the message of a plan with nothing to check."""
    blocked = [what for what, p in (("start", start), ("goal", goal)) if not world.is_free(p)]
    return f"{' and '.join(blocked)} inside an obstacle: nothing to check" if blocked else ""
