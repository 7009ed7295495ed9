"""The models verifly asks of an engine, for a World, in the two encodings.

* **lean** (default): variables `x, y, z` only; each move's guard says its target is
  not blocked, with the blocked region as the union of coalesced grid boxes. One state
  per reachable free point.
* **seed**: the 2021 prototype's example model reproduced: a `step`
  variable alternating move / check, `[change_pos]` moves, one module per object
  blocking `[check]` inside it. Entering an object deadlocks (Storm and PRISM add a
  self-loop), so the goal is never reached that way. About twice the states of lean,
  the same optimal lengths; kept to compare.

Three kinds, as the seed's model creator made them: the basic model (start to goal), the
new-path model (the basic model from another start) and the check model (held to a
given path, lean only).
Obstacles come from `World.inflated_ranges()`, i.e. World's box-to-grid rule exactly.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from verifly.model.parts import (
    LEAN_NAMES,
    OBJECTIVE,
    REACHABILITY,
    SEED_NAMES,
    BlockedTargets,
    Goal,
    GridMovement,
    MoveReward,
    Objective,
    PathMovement,
    SeedMovement,
    SeedObjects,
)
from verifly.model.prism_model import PrismModel
from verifly.model.program import Part, Program, assemble
from verifly.model.regions import IndexBox, coalesce, mask_boxes
from verifly.moves import MOVE_ACTIONS, move_between
from verifly.triples import index3
from verifly.world import Index3, World

Encoding = Literal["lean", "seed"]
ENCODINGS: tuple[str, ...] = ("lean", "seed")


@dataclass(frozen=True)
class PositionOf:
    """Reads the drone's grid point out of a state valuation (picklable, unlike a lambda)."""

    names: tuple[str, str, str]

    def __call__(self, valuation: Mapping[str, int]) -> Index3:
        return (
            int(valuation[self.names[0]]),
            int(valuation[self.names[1]]),
            int(valuation[self.names[2]]),
        )


def object_boxes(world: World) -> list[tuple[int, IndexBox]]:
    """Each object's blocked index box (World's rule), by object id."""
    return [(obj_id, IndexBox(lo, hi)) for obj_id, lo, hi in world.inflated_ranges()]


# `coalesce` compares every pair of boxes, again after each merge: cubic in the worst
# case. A mesh's world has thousands of boxes (the bundled city's 938 took six minutes),
# so past this many the blocked mask itself is cut into boxes, in time linear in the grid.
COALESCE_LIMIT = 64


def blocked_boxes(world: World) -> list[IndexBox]:
    """Few boxes whose union is exactly `world.blocked`."""
    if world.object_count > COALESCE_LIMIT:
        return mask_boxes(world.blocked)
    return coalesce(b for _, b in object_boxes(world))


def model_header(world: World, what: str, start: Index3, goal: Index3) -> list[str]:
    """The comment lines every written model opens with: `what` it is, its grid, start
    and goal (each model kind adds its features and objective)."""
    return [
        f"verifly {what} (written by verifly; opens in PRISM 4.x)",
        f"grid {world.shape[0]} x {world.shape[1]} x {world.shape[2]} points, "
        f"{world.grid.alpha:g} cm apart; x north, y east, z up",
        f"start {start}, goal {goal}; {world.object_count} object(s)",
    ]


def _header(world: World, kind: str, encoding: str, start: Index3, goal: Index3) -> list[str]:
    return [
        *model_header(world, f"{kind} model, {encoding} encoding", start, goal),
        f"objective: {OBJECTIVE}, reward 1 per move; infinite means unreachable",
    ]


def _check_point(world: World, point: Index3, what: str) -> Index3:
    point = index3(point)  # a caller may pass a list or numpy ints
    if not world.grid.contains(point):
        raise ValueError(f"{what} {point} is outside the grid {world.shape}")
    return point


def free_parts(world: World, start: Index3, goal: Index3, encoding: str) -> list[Part]:
    """The parts of the basic / new-path model: movement, obstacles, goal, reward, objective."""
    if encoding == "lean":
        return [
            GridMovement(world.shape, start),
            BlockedTargets(tuple(blocked_boxes(world)), world.shape),
            Goal.at(goal, LEAN_NAMES),
            MoveReward(MOVE_ACTIONS),
            Objective(),
        ]
    if encoding == "seed":
        return [
            SeedMovement(world.shape, start),
            SeedObjects(tuple(object_boxes(world))),
            Goal.at(goal, SEED_NAMES, formula="goal"),
            MoveReward(("change_pos",)),
            Objective(),
        ]
    raise ValueError(f"unknown encoding {encoding!r} (choose from {', '.join(ENCODINGS)})")


def to_prism_model(
    program: Program, *, name: str, names: tuple[str, str, str], meta: Mapping[str, object]
) -> PrismModel:
    props = program.properties
    return PrismModel(
        name=name,
        text=program.render(),
        objective=props[0],
        extra_properties=tuple(props[1:]),
        position=PositionOf(names),
        move_actions=tuple(a for a in program.actions if a != "check"),
        variables=tuple(v.name for v in program.variables),
        meta=dict(meta),
    )


def build_model(
    world: World,
    *,
    start: Index3 | None = None,
    encoding: str = "lean",
    name: str | None = None,
) -> PrismModel:
    """The basic model (from the world's start) or, given `start`, the new-path model."""
    kind = "basic" if start is None else "new_path"
    start = _check_point(world, world.start_index if start is None else start, "start")
    goal = _check_point(world, world.goal_index, "goal")
    program = assemble(
        free_parts(world, start, goal, encoding), header=_header(world, kind, encoding, start, goal)
    )
    names = LEAN_NAMES if encoding == "lean" else SEED_NAMES
    return to_prism_model(
        program,
        name=name or ("model" if kind == "basic" else "new_path_model"),
        names=names,
        meta={"kind": kind, "encoding": encoding, "start": start, "goal": goal},
    )


def build_check_model(
    world: World, path: Sequence[Index3], *, name: str = "check_model"
) -> PrismModel:
    """The check model: can the drone still fly `path` from its first point to its last?"""
    pts = tuple(_check_point(world, p, "path point") for p in path)
    if not pts:
        raise ValueError("a path needs at least one point")
    used = tuple(
        dict.fromkeys(move_between(p, q).action for p, q in zip(pts, pts[1:], strict=False))
    )
    parts: list[Part] = [
        PathMovement(pts, world.shape),
        BlockedTargets(tuple(blocked_boxes(world)), world.shape, actions=used),
        Goal(f"wp={len(pts) - 1}"),
        MoveReward(used),
        # Pmax first: its scheduler is followed as far as the path goes, which tells
        # where it is blocked; a reward objective would be infinite from the start.
        Objective((REACHABILITY, OBJECTIVE)),
    ]
    program = assemble(parts, header=_header(world, "check", "lean", pts[0], pts[-1]))
    return to_prism_model(
        program,
        name=name,
        names=LEAN_NAMES,
        meta={
            "kind": "check",
            "encoding": "lean",
            "start": pts[0],
            "goal": pts[-1],
            "moves": len(pts) - 1,
        },
    )
