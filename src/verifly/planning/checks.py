"""Can a plan still be flown? The check models of a path and of a mission's schedule.

`check_path` holds the drone to a path's points (the path-check model, `check_model.pm`);
`check_schedule` holds it to a schedule's actions with every mission feature on
(`mission_check_model.pm`), so it fails where the world changed under the plan.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from verifly.engines.base import Engine
from verifly.model import build_check_model
from verifly.model.features import Mission
from verifly.model.missions import build_mission_check_model, grid_point, known_drones_of
from verifly.planning.common import Clock, timings
from verifly.planning.result import CheckResult
from verifly.world import Index3, World


def _distinct(path: Sequence[Sequence[int]]) -> list[Index3]:
    out: list[Index3] = []
    for p in path:
        q = (int(p[0]), int(p[1]), int(p[2]))
        if not out or out[-1] != q:
            out.append(q)
    return out


def check_path(
    world: World, path: Sequence[Index3], *, engine: Engine, workdir: Path, timeout: float
) -> CheckResult:
    """Whether the drone, held to `path` and starting at its first point, reaches its end.

    Consecutive repeated points are dropped; other points must be one unit move apart
    (ValueError otherwise).
    """
    clock = Clock()
    pts = _distinct(path)
    model = build_check_model(world, pts)
    generate = clock.total()
    if not world.is_free(pts[0]):
        model_path, _ = model.write(workdir)
        return CheckResult(
            ok=False, path=tuple(pts), reached=-1, blocked_at=0, engine=engine.name,
            states=0, transitions=0, timings=timings(None, generate, clock.total()),
            model_file=str(model_path), precision="",
            message="the path's first point is inside an obstacle",
        )  # fmt: skip
    result = engine.solve(model, workdir=workdir, timeout=clock.left(timeout))
    reached = max((int(v.get("wp", 0)) for v in result.run), default=0)
    ok = reached == len(pts) - 1 and result.value > 0.5
    return CheckResult(
        ok=ok, path=tuple(pts), reached=reached, blocked_at=None if ok else reached + 1,
        engine=result.engine, states=result.states, transitions=result.transitions,
        timings=timings(result, generate, clock.total()),
        model_file=str(workdir / f"{model.name}.pm"), precision=result.precision,
        message=result.message,
    )  # fmt: skip


def check_schedule(
    world: World,
    mission: Mission,
    path: Sequence[Index3],
    waits: Sequence[int] | None,
    *,
    battery_level: int | None,
    start_step: int,
    engine: Engine,
    workdir: Path,
    timeout: float,
) -> CheckResult:
    """Whether the rest of a schedule still flies: `reached` and `blocked_at` are path
    indices, as for `check_path`."""
    clock = Clock()
    pts = [grid_point(world, p, "path point") for p in path]
    w = list(waits) if waits is not None else [0] * len(pts)
    model = build_mission_check_model(
        world, mission, pts, w, battery_level=battery_level, start_step=start_step
    )
    generate = clock.total()
    # Path index reached after each number of steps taken.
    index_after = [0]
    for i, wi in enumerate(w):
        if i > 0:
            index_after.append(i)
        index_after += [i] * int(wi)
    model_file = str(workdir / f"{model.name}.pm")
    unsafe = [d for d in known_drones_of(mission.known_drones) if d.too_close(pts[0], start_step)]
    if not world.is_free(pts[0]) or unsafe:
        model.write(workdir)
        return CheckResult(
            ok=False, path=tuple(pts), reached=-1, blocked_at=0, engine=engine.name,
            states=0, transitions=0, timings=timings(None, generate, clock.total()),
            model_file=model_file, precision="",
            message="the path's first point is inside an obstacle"
            if not world.is_free(pts[0])
            else f"the path's first point is too close to drone {unsafe[0].name!r}",
        )  # fmt: skip
    result = engine.solve(model, workdir=workdir, timeout=clock.left(timeout))
    taken = max((int(v.get("k", 0)) for v in result.run), default=0)
    ok = taken == len(index_after) - 1 and result.value > 0.5
    reached = index_after[taken]
    blocked_at = None
    if not ok:
        # The step that fails moves on to the next point, or waits at this one.
        blocked_at = index_after[taken + 1] if taken + 1 < len(index_after) else reached
    return CheckResult(
        ok=ok, path=tuple(pts), reached=reached, blocked_at=blocked_at,
        engine=result.engine, states=result.states, transitions=result.transitions,
        timings=timings(result, generate, clock.total()), model_file=model_file,
        precision=result.precision, message=result.message,
    )  # fmt: skip
