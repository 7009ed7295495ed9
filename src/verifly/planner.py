"""Paths from model checking: plan a path, re-plan from a point, check a path still flies.

This is what the engine's answer means for the drone (seed 5.2, 5.3): the scheduler's
run from the initial state, read as grid points, is the path; an infinite minimal
expected number of moves means no path (a normal result, `reachable=False`, not an
exception). Points are grid indices; `path_ned` gives the same points as AirSim API
positions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from verifly.engines.base import Engine, EngineResult, PrismModel
from verifly.errors import EngineError, EngineTimeout
from verifly.model import build_check_model, build_model
from verifly.world import Index3, Vec3, World

Kind = Literal["basic", "new_path"]


@dataclass(frozen=True)
class Plan:
    """A planned path and the certificate behind it."""

    reachable: bool
    length: int | None
    path: tuple[Index3, ...]
    path_ned: tuple[Vec3, ...]
    engine: str
    states: int
    transitions: int
    timings: Mapping[str, float]
    model_file: str
    precision: str
    encoding: str = "lean"
    kind: str = "basic"
    start: Index3 = (0, 0, 0)
    goal: Index3 = (0, 0, 0)
    value: float = math.inf
    message: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: tuples become lists, an infinite value becomes None."""
        d = asdict(self)
        d["path"] = [list(p) for p in self.path]
        d["path_ned"] = [list(p) for p in self.path_ned]
        d["start"], d["goal"] = list(self.start), list(self.goal)
        d["timings"] = dict(self.timings)
        d["value"] = self.value if math.isfinite(self.value) else None
        return d


@dataclass(frozen=True)
class CheckResult:
    """Whether a path can still be flown from its first point to its last.

    `reached` is the index of the last path point the check model gets to; when the
    path is blocked, `blocked_at = reached + 1` is the first point it cannot enter
    (0 when the first point itself is blocked).
    """

    ok: bool
    path: tuple[Index3, ...]
    reached: int
    blocked_at: int | None
    engine: str
    states: int
    transitions: int
    timings: Mapping[str, float]
    model_file: str
    precision: str
    message: str = ""


@dataclass
class _Clock:
    t0: float = field(default_factory=time.perf_counter)

    def left(self, timeout: float) -> float:
        left = timeout - (time.perf_counter() - self.t0)
        if left <= 0:
            raise EngineTimeout(f"the {timeout:g} s time-out passed before the engine started")
        return left

    def total(self) -> float:
        return time.perf_counter() - self.t0


def _timings(result: EngineResult | None, generate: float, total: float) -> dict[str, float]:
    t = result.timings if result is not None else {}
    return {
        "generate": generate,
        "build": float(t.get("build", 0.0)),
        "check": float(t.get("check", 0.0)) + float(t.get("run", 0.0)),
        "total": total,
    }


def _positions(model: PrismModel, run: Sequence[Mapping[str, int]]) -> list[Index3]:
    """Grid points along a run, without the repeats of non-move steps (seed's `[check]`)."""
    if model.position is None:
        raise EngineError(f"model {model.name} does not say how to read a position")
    out: list[Index3] = []
    for valuation in run:
        p = model.position(valuation)
        if not out or out[-1] != p:
            out.append(p)
    return out


def _ned(world: World, p: Index3) -> Vec3:
    x, y, z = world.grid_to_ned(p)
    return (x + 0.0, y + 0.0, z + 0.0)  # no -0.0 in printed paths


def plan_path(
    world: World,
    *,
    start: Index3 | None = None,
    engine: Engine,
    encoding: str = "lean",
    kind: Kind = "basic",
    workdir: Path,
    timeout: float = 120.0,
) -> Plan:
    """The fewest-moves path from `start` (default: the world's start) to the goal.

    `kind="new_path"` is the seed's new-path model (5.7): the basic model from another
    start, e.g. the drone's current point; it needs `start`. The model is written to
    `workdir` as `model.pm` / `new_path_model.pm` with its `.props`.

    `encoding="explicit"` (Storm only) checks a model built with numpy instead of the
    PRISM text (see `verifly.engines.storm_explicit` for what is certified); the lean
    PRISM file of the same model is still written. `encoding="auto"` (the scenario's
    default) is explicit with Storm and lean with any other engine.
    """
    clock = _Clock()
    if kind not in ("basic", "new_path"):
        raise ValueError(f"kind must be 'basic' or 'new_path', not {kind!r}")
    if kind == "new_path" and start is None:
        raise ValueError("a new-path plan needs the point to start from")
    if encoding == "auto":
        encoding = auto_encoding(engine)
    if encoding == "explicit":
        return _plan_explicit(world, start=start, engine=engine, kind=kind,
                              workdir=Path(workdir), timeout=timeout)  # fmt: skip
    s = tuple(int(c) for c in (start if start is not None else world.start_index))
    goal = world.goal_index
    model = build_model(
        world,
        start=None if start is None else s,
        encoding=encoding,
        name="new_path_model" if kind == "new_path" else "model",
    )
    generate = clock.total()
    common = dict(encoding=encoding, kind=kind, start=s, goal=goal)
    blocked = [what for what, p in (("start", s), ("goal", goal)) if not world.is_free(p)]
    if blocked:
        model_path, _ = model.write(Path(workdir))
        return Plan(
            reachable=False,
            length=None,
            path=(),
            path_ned=(),
            engine=engine.name,
            states=0,
            transitions=0,
            timings=_timings(None, generate, clock.total()),
            model_file=str(model_path),
            precision="",
            message=f"{' and '.join(blocked)} inside an obstacle: nothing to check",
            **common,  # type: ignore[arg-type]
        )
    result = engine.solve(model, workdir=Path(workdir), timeout=clock.left(timeout))
    model_file = str(Path(workdir) / f"{model.name}.pm")
    timings = _timings(result, generate, clock.total())
    if not result.finite:
        return Plan(
            reachable=False,
            length=None,
            path=(),
            path_ned=(),
            engine=result.engine,
            states=result.states,
            transitions=result.transitions,
            timings=timings,
            model_file=model_file,
            precision=result.precision,
            value=result.value,
            message=result.message,
            **common,  # type: ignore[arg-type]
        )
    path = _positions(model, result.run)
    if not path or path[0] != s or path[-1] != goal:
        raise EngineError(
            f"{result.engine}'s strategy from {s} stops at {path[-1] if path else None}, "
            f"not at the goal {goal}, though it says the goal is {result.value:g} moves away"
        )
    length = len(path) - 1
    message = result.message
    if abs(result.value - length) > 1e-3 * max(1.0, length):
        message = (message + "; " if message else "") + (
            f"path has {length} moves but the engine's value is {result.value:g}"
        )
    return Plan(
        reachable=True,
        length=length,
        path=tuple(path),
        path_ned=tuple(_ned(world, p) for p in path),
        engine=result.engine,
        states=result.states,
        transitions=result.transitions,
        timings=timings,
        model_file=model_file,
        precision=result.precision,
        value=result.value,
        message=message,
        **common,  # type: ignore[arg-type]
    )


def check_path(
    world: World,
    path: Sequence[Index3],
    *,
    engine: Engine,
    workdir: Path,
    timeout: float = 120.0,
) -> CheckResult:
    """Whether the drone, held to `path` and starting at its first point, reaches its end.

    Writes `check_model.pm` (seed 5.6). Consecutive repeated points are dropped; other
    points must be one unit move apart (ValueError otherwise).
    """
    clock = _Clock()
    pts: list[Index3] = []
    for p in path:
        q = tuple(int(c) for c in p)
        if not pts or pts[-1] != q:
            pts.append(q)  # type: ignore[arg-type]
    model = build_check_model(world, pts)
    generate = clock.total()
    if not world.is_free(pts[0]):
        model_path, _ = model.write(Path(workdir))
        return CheckResult(
            ok=False,
            path=tuple(pts),
            reached=-1,
            blocked_at=0,
            engine=engine.name,
            states=0,
            transitions=0,
            timings=_timings(None, generate, clock.total()),
            model_file=str(model_path),
            precision="",
            message="the path's first point is inside an obstacle",
        )
    result = engine.solve(model, workdir=Path(workdir), timeout=clock.left(timeout))
    reached = max((int(v.get("wp", 0)) for v in result.run), default=0)
    ok = reached == len(pts) - 1 and result.value > 0.5
    return CheckResult(
        ok=ok,
        path=tuple(pts),
        reached=reached,
        blocked_at=None if ok else reached + 1,
        engine=result.engine,
        states=result.states,
        transitions=result.transitions,
        timings=_timings(result, generate, clock.total()),
        model_file=str(Path(workdir) / f"{model.name}.pm"),
        precision=result.precision,
        message=result.message,
    )


def auto_encoding(engine: Engine) -> str:
    """The encoding `auto` stands for: numpy-built models where the engine declares the
    grid route (`capabilities.explicit_routes`), lean text otherwise. A wrapper passes
    its engine's declaration through, so it takes the same route."""
    return "explicit" if "grid" in engine.capabilities.explicit_routes else "lean"


# -- the explicit route (issue 6): Storm on numpy-built models, the lean PRISM file exported
def _plan_explicit(
    world: World,
    *,
    start: Index3 | None,
    engine: Engine,
    kind: str,
    workdir: Path,
    timeout: float,
) -> Plan:
    """`plan_path` for `encoding="explicit"`: same Plan, certificate in `precision`."""
    clock = _Clock()
    s = tuple(int(c) for c in (start if start is not None else world.start_index))
    goal = world.goal_index
    model = build_model(
        world,
        start=None if start is None else s,  # type: ignore[arg-type]
        encoding="lean",
        name="new_path_model" if kind == "new_path" else "model",
    )
    model_path, _ = model.write(workdir)
    generate = clock.total()
    left = clock.left(timeout)
    result = engine.solve_explicit(
        model,
        "grid",
        lambda ex: ex.solve_world(world, s, timeout=left),
        timeout=left,  # type: ignore[arg-type]
    )
    t = result.timings
    timings = {
        "generate": generate + t.get("mask", 0.0) + t.get("bfs", 0.0),
        "build": t.get("build", 0.0) + t.get("load", 0.0),
        "check": t.get("check", 0.0) + t.get("check_lower", 0.0) + t.get("run", 0.0),
        "total": clock.total(),
    }
    path = tuple(result.path)
    return Plan(
        reachable=result.finite,
        length=len(path) - 1 if result.finite else None,
        path=path if result.finite else (),
        path_ned=tuple(_ned(world, p) for p in path) if result.finite else (),
        engine=result.engine,
        states=result.states,
        transitions=result.transitions,
        timings=timings,
        model_file=str(model_path),
        precision=result.precision,
        encoding="explicit",
        kind=kind,
        start=s,  # type: ignore[arg-type]
        goal=goal,
        value=result.value,
        message=result.message,
    )
