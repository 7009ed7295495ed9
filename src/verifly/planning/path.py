"""The plain plan: the fewest moves from a start to the goal (the seed's basic and new-path models).

The scheduler's run from the initial state, read as grid points, is the path; an
infinite minimal expected number of moves means no path (`reachable=False`, not an
exception). With the `explicit` encoding Storm checks a numpy-built model instead of
the PRISM text (`verifly.engines.storm.explicit` says what is certified); the lean
PRISM file of the same model is still written, it is what a user opens.
"""

from __future__ import annotations

from pathlib import Path

from verifly.engines.base import Engine, PrismModel
from verifly.errors import EngineError
from verifly.model import build_model
from verifly.planning.common import (
    Clock,
    blocked_ends,
    explicit_timings,
    ned_path,
    positions,
    timings,
)
from verifly.planning.result import MIN_MOVES, Plan
from verifly.world import Index3, World


def _index(p: Index3) -> Index3:
    return (int(p[0]), int(p[1]), int(p[2]))


def _model(
    world: World, start: Index3 | None, kind: str, encoding: str
) -> tuple[Index3, Index3, PrismModel]:
    """(start, goal, the plain model from start): the world's start unless one is given."""
    s = _index(world.start_index if start is None else start)
    model = build_model(
        world,
        start=None if start is None else s,
        encoding=encoding,
        name="new_path_model" if kind == "new_path" else "model",
    )
    return s, world.goal_index, model


def plan_text(
    world: World,
    *,
    start: Index3 | None,
    kind: str,
    engine: Engine,
    encoding: str,
    workdir: Path,
    timeout: float,
) -> Plan:
    """The fewest-moves plan on the PRISM text of the model (any engine)."""
    clock = Clock()
    start, goal, model = _model(world, start, kind, encoding)
    generate = clock.total()
    blocked = blocked_ends(world, start, goal)
    if blocked:
        model_path, _ = model.write(workdir)
        return Plan(
            reachable=False, path=(), path_ned=(), engine=engine.name, states=0,
            transitions=0, timings=timings(None, generate, clock.total()),
            model_file=str(model_path), precision="", message=blocked,
            kind=kind, encoding=encoding, start=start, goal=goal, objective=MIN_MOVES,
        )  # fmt: skip
    result = engine.solve(model, workdir=workdir, timeout=clock.left(timeout))
    model_file = str(workdir / f"{model.name}.pm")
    took = timings(result, generate, clock.total())
    if not result.finite:
        return Plan(
            reachable=False, path=(), path_ned=(), engine=result.engine,
            states=result.states, transitions=result.transitions, timings=took,
            model_file=model_file, precision=result.precision, value=result.value,
            message=result.message,
            kind=kind, encoding=encoding, start=start, goal=goal, objective=MIN_MOVES,
        )  # fmt: skip
    path = positions(model, result.run)
    if not path or path[0] != start or path[-1] != goal:
        raise EngineError(
            f"{result.engine}'s strategy from {start} stops at {path[-1] if path else None}, "
            f"not at the goal {goal}, though it says the goal is {result.value:g} moves away"
        )
    length = len(path) - 1
    message = result.message
    if abs(result.value - length) > 1e-3 * max(1.0, length):
        message = (message + "; " if message else "") + (
            f"path has {length} moves but the engine's value is {result.value:g}"
        )
    return Plan(
        reachable=True, path=tuple(path), path_ned=ned_path(world, path),
        engine=result.engine, states=result.states, transitions=result.transitions,
        timings=took, model_file=model_file, precision=result.precision,
        value=result.value, message=message, probability=1.0,
        expected_moves=float(length), time_steps=length,
        kind=kind, encoding=encoding, start=start, goal=goal, objective=MIN_MOVES,
    )  # fmt: skip


def plan_explicit(
    world: World,
    *,
    start: Index3 | None,
    kind: str,
    engine: Engine,
    workdir: Path,
    timeout: float,
) -> Plan:
    """The fewest-moves plan on Storm's numpy-built model; certificate in `precision`."""
    clock = Clock()
    start, goal, model = _model(world, start, kind, "lean")
    model_path, _ = model.write(workdir)
    generate = clock.total()
    left = clock.left(timeout)
    result = engine.solve_explicit(
        model, "grid", lambda ex: ex.solve_world(world, start, timeout=left), timeout=left
    )
    path = tuple(result.path) if result.finite else ()
    n = len(path) - 1
    return Plan(
        reachable=result.finite, path=path, path_ned=ned_path(world, path),
        engine=result.engine, states=result.states, transitions=result.transitions,
        timings=explicit_timings(result.timings, generate, clock.total()),
        model_file=str(model_path), precision=result.precision, value=result.value,
        message=result.message, probability=1.0 if result.finite else 0.0,
        expected_moves=float(n) if result.finite else None,
        time_steps=n if result.finite else None,
        kind=kind, encoding="explicit", start=start, goal=goal, objective=MIN_MOVES,
    )  # fmt: skip
