"""PRISM models where moves are uncertain: wind, and another drone moving at random.

Both are MDPs whose plan is a *policy*; `verifly.planning.policy` turns Storm's answer into
one. Each model is plain PRISM text (it opens unchanged in PRISM 4.x) with the labels
`"goal"` (at the goal, not crashed) and `"crash"`, the reward `"moves"` (1 per command
the drone obeys) and the property `Pmax=? [ F "goal" ]`. Goal and crash are absorbing:
there the only command is `[halt]`, which costs nothing, so no state deadlocks.

Wind (`build_wind_model`)
-------------------------
State `x, y, z, c` (c = crashed). A move may only be *commanded* into a free point of
the grid; it then succeeds with `success`, otherwise the drone drifts from where it is
to a neighbouring point instead: `perpendicular` splits the rest evenly over the unit
moves at right angles to the intended one (only along axes with more than one grid
point, so a flat world drifts sideways, never up), `downwind` sends it all one point
along `direction`. A drift into an obstacle or out of the grid is a crash; a crashed
state is the single state `x=y=z=0, c=1`.

The other drone (`build_prob_drone_model`)
------------------------------------------
The other drone is a Markov chain on its route `r[0..n-1]`, independent of ours. Its
state is its *progress* `k` (the route index it has reached); each step it advances to
`r[k+1]` with `p_advance`, hovers at `r[k]` with `p_hover`, or with `p_drift` is blown
for that one step to a uniformly chosen free neighbour of `r[k]` without losing its
progress (a gust it recovers from: the next step starts from `k` again). At `r[n-1]`
it hovers for good. Both drones step together; after each step, if our point is within
`safety_distance` (Chebyshev, grid points) of theirs, we have crashed. Reaching the
goal ends our mission (what they do afterwards does not matter); a crash in the same
step as reaching the goal counts as a crash. Our drone may also `[wait]` (hover one
step), which counts as a move. Passing through each other between two grid points is
not modelled, only sharing a point (within the safety distance) after a step.

Two encodings of the same chain:

* `product`: the seed's "too complex" other drone: our position times theirs (`ox, oy,
  oz`) and their progress `k`. A policy may react to everything about them.
* `progress` (default): our position times their progress `k` only; where they are in
  a step is drawn inside the step, so a drift costs no state. Exact, not a bound: their
  position given `k` is drawn afresh every step, so knowing it adds nothing to `k`
  about the future, and the optimal reactive policy on `(x, y, z, k)` achieves the same
  maximum as on the product (the tests compare both). States drop from
  `points x (1 + drift neighbours) x n` to `points x n`, transitions likewise, and the
  PRISM text no longer has their position variables at all.

Neither is open-loop: the policy reads `k`, so the controller has to observe the other
drone (see `verifly.planning.progress_of`). What stays a product is inherent to
reacting: the value of a point depends on how far along they are.

One module though over 400 lines: the wind and the other-drone models share their
parts (drifts, the crash flag, `WaitAndHalt`, `SafeGoal`) and must stay the same
semantics, which the explicit twins (`explicit.wind`, `explicit.drone`) are tested
against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Literal

from verifly.model.encodings import PositionOf, blocked_boxes, model_header
from verifly.model.parts import LEAN_NAMES, BlockedTargets, GridMovement
from verifly.model.prism_model import PrismModel
from verifly.model.probabilities import distribution, exact, prob_text
from verifly.model.program import Command, Fragment, Module, Part, RewardItem, Variable, assemble
from verifly.model.regions import IndexBox, box_condition
from verifly.moves import ACTION_DELTAS, MOVES, WAIT, Move, move_of, step
from verifly.triples import index3
from verifly.world import Index3, World

GOAL_PROPERTY = 'Pmax=? [ F "goal" ]'
CRASH_LABEL = "crash"
HALT = "halt"
CRASH_VAR = "c"
ProbEncoding = Literal["progress", "product"]
PROB_ENCODINGS: tuple[str, ...] = ("progress", "product")


def _num(p: Fraction) -> str:
    """A probability as exact PRISM text (`0.025`, `1/3`; see `model.probabilities`)."""
    return prob_text(exact(p))


def _at(point: Index3, names: Sequence[str] = LEAN_NAMES) -> str:
    return " & ".join(f"{n}={c}" for n, c in zip(names, point, strict=True))


def _point(p: Sequence[int]) -> Index3:
    """A grid point as a tuple of three Python ints (from a list or numpy values)."""
    return (int(p[0]), int(p[1]), int(p[2]))


def _full_domains(shape: Index3) -> list[tuple[int, int]]:
    return [(0, s - 1) for s in shape]


def off_formula(move: Move, shape: Index3, boxes: Sequence[IndexBox]) -> str:
    """True where one step of `move` leaves the grid or enters a blocked point."""
    v = LEAN_NAMES[move.axis]
    edge = f"{v}={shape[move.axis] - 1}" if move.delta > 0 else f"{v}=0"
    terms = [box_condition(LEAN_NAMES, b, _full_domains(shape), move.vector) for b in boxes]
    terms = [t for t in terms if t != "false"]
    if "true" in terms:
        return "true"
    return " | ".join([edge, *terms])


def drift_moves(intended: Move, shape: Index3, drift: str, direction: Index3 | None) -> list[Move]:
    """Where a failed move goes instead (see the module doc)."""
    if drift == "downwind":
        assert direction is not None
        return [move_of(direction)]
    return [m for m in MOVES if m.axis != intended.axis and shape[m.axis] > 1]


def _move_to(move: Move, guard_off: str | None) -> str:
    """The update of one step of `move`; with `guard_off`, a crash when that holds."""
    parts = []
    for k, v in enumerate(LEAN_NAMES):
        target = f"{v}{'+' if move.delta > 0 else '-'}1" if k == move.axis else v
        if guard_off is None:
            if k == move.axis:
                parts.append(f"({v}'={target})")
        else:
            parts.append(f"({v}'=({guard_off}) ? 0 : {target})")
    if guard_off is not None:
        parts.append(f"({CRASH_VAR}'=({guard_off}) ? 1 : 0)")
    return " & ".join(parts)


@dataclass(frozen=True)
class WindMovement:
    """The drone in wind: a commanded move succeeds with `success`, else drifts."""

    shape: Index3
    start: Index3
    goal: Index3
    boxes: tuple[IndexBox, ...]
    success: float
    drift: str = "perpendicular"
    direction: Index3 | None = None

    def fragment(self) -> Fragment:
        formulas = [("at_goal", _at(self.goal))]
        for m in MOVES:
            formulas.append((f"off_{m.action}", off_formula(m, self.shape, self.boxes)))
        variables = (
            *(Variable(n, 0, s - 1, p) for n, s, p in zip(LEAN_NAMES, self.shape, self.start,
                                                           strict=True)),
            Variable(CRASH_VAR, 0, 1, 0),
        )  # fmt: skip
        commands = []
        for m in MOVES:
            if self.shape[m.axis] == 1:
                continue
            success = exact(self.success)  # rational: the branches sum to exactly 1
            branches = [(success, _move_to(m, None))]
            drifts = drift_moves(m, self.shape, self.drift, self.direction)
            rest = 1 - success
            if rest > 0 and drifts:
                for d in drifts:
                    if d == m:
                        branches[0] = (branches[0][0] + rest / len(drifts), branches[0][1])
                    else:
                        branches.append((rest / len(drifts), _move_to(d, f"off_{d.action}")))
            elif rest > 0:
                branches[0] = (Fraction(1), branches[0][1])
            update = " + ".join(f"{_num(p)} : {u}" for p, u in branches)
            guard = f"{CRASH_VAR}=0 & !at_goal & !off_{m.action}"
            commands.append(Command(m.action, guard, update))
        commands.append(Command(HALT, f"{CRASH_VAR}=1 | at_goal", "true"))
        return Fragment(
            comment=(
                f"The drone in wind: a move succeeds with {self.success:g}, else drifts "
                f"({self.drift}); off_<move>: that step leaves the grid or hits an obstacle."
            ),
            formulas=tuple(formulas),
            modules=(Module("drone", variables, tuple(commands)),),
        )


@dataclass(frozen=True)
class Outcome:
    """One outcome of the other drone's step: probability, new progress, where it is."""

    p: Fraction  # exact, so a step's outcomes sum to exactly 1
    k: int
    at: Index3


def drone_chain(
    route: Sequence[Index3],
    free: Sequence[Sequence[Sequence[bool]]] | None,
    shape: Index3,
    p_advance: float,
    p_hover: float,
    p_drift: float,
) -> list[list[Outcome]]:
    """The other drone's step from each progress `k` (see the module doc).

    `free[x][y][z]` says which points it may drift to (None: every point in the grid).
    Outcomes with the same progress and point are merged.
    """
    n = len(route)
    advance, hover, drifting = distribution([exact(p_advance), exact(p_hover), exact(p_drift)])
    out: list[list[Outcome]] = []
    for k, here in enumerate(route):
        if k == n - 1:
            out.append([Outcome(Fraction(1), k, _point(here))])
            continue
        raw: list[tuple[Fraction, int, Sequence[int]]] = [
            (advance, k + 1, route[k + 1]),
            (hover, k, here),
        ]
        nbrs = []
        for m in MOVES:
            q = step(here, m.vector)
            if 0 <= q[m.axis] < shape[m.axis] and (free is None or free[q[0]][q[1]][q[2]]):
                nbrs.append(q)
        raw += [(drifting / len(nbrs), k, q) for q in nbrs] if nbrs else [(drifting, k, here)]
        branches: dict[tuple[int, Index3], Fraction] = {}
        for p, kk, at in raw:
            if p > 0:
                key = (kk, _point(at))
                branches[key] = branches.get(key, Fraction(0)) + p
        out.append([Outcome(p, kk, at) for (kk, at), p in branches.items()])
    return out


def _hit(target_shift: Sequence[int], at: Index3, sd: int, shape: Index3) -> str:
    """Condition on x, y, z that our point after a step of `target_shift` is within `sd` of `at`."""
    box = IndexBox(index3(a - sd for a in at), index3(a + sd for a in at))
    return box_condition(LEAN_NAMES, box, _full_domains(shape), target_shift)


OUR_ACTIONS: tuple[tuple[str, Index3], ...] = tuple(ACTION_DELTAS.items())


@dataclass(frozen=True)
class OtherDroneChain:
    """The other drone's chain as a module that steps with every command of ours.

    `track_position` (the product encoding) keeps their point in `ox, oy, oz`; without it
    (the progress encoding) only `k` is kept. It owns the crash flag `c`, since a crash
    depends on both drones' new points.
    """

    route: tuple[Index3, ...]
    chain: tuple[tuple[Outcome, ...], ...]
    shape: Index3
    safety_distance: int
    actions: tuple[str, ...]
    track_position: bool
    crashed_at_start: bool

    def fragment(self) -> Fragment:
        n = len(self.route)
        variables = [Variable("k", 0, n - 1, 0), Variable(CRASH_VAR, 0, 1,
                                                          int(self.crashed_at_start))]  # fmt: skip
        if self.track_position:
            variables += [
                Variable(f"o{v}", 0, s - 1, c)
                for v, s, c in zip(LEAN_NAMES, self.shape, self.route[0], strict=True)
            ]
        shifts = dict(OUR_ACTIONS)
        commands = []
        for action in self.actions:
            for k, outcomes in enumerate(self.chain):
                branches = []
                for o in outcomes:
                    up = [f"(k'={o.k})"] if o.k != k else []
                    if self.track_position:
                        up += [f"(o{v}'={c})" for v, c in zip(LEAN_NAMES, o.at, strict=True)]
                    hit = _hit(shifts[action], o.at, self.safety_distance, self.shape)
                    if hit == "true":
                        up.append(f"({CRASH_VAR}'=1)")
                    elif hit != "false":
                        up.append(f"({CRASH_VAR}'={hit} ? 1 : 0)")
                    branches.append((o.p, " & ".join(up) or "true"))
                if len(branches) == 1:
                    update = branches[0][1]
                else:
                    update = " + ".join(f"{_num(p)} : {u}" for p, u in branches)
                commands.append(Command(action, f"k={k}", update))
        return Fragment(
            comment=(
                f"The other drone: progress k on its {n}-point route"
                + (", its point ox, oy, oz" if self.track_position else "")
                + f"; c: within {self.safety_distance} of it after a step."
            ),
            modules=(Module("other", tuple(variables), tuple(commands)),),
        )


@dataclass(frozen=True)
class WaitAndHalt:
    """Our drone's `[wait]` (hover one step) and `[halt]` at goal or crash."""

    def fragment(self) -> Fragment:
        return Fragment(
            modules=(
                Module(
                    "hover",
                    (),
                    (
                        Command(WAIT, "true"),
                        Command(HALT, f"{CRASH_VAR}=1 | at_goal"),
                    ),
                ),
            ),
        )


@dataclass(frozen=True)
class Running:
    """Commands of ours only while neither at the goal nor crashed."""

    actions: tuple[str, ...]
    goal: Index3

    def fragment(self) -> Fragment:
        return Fragment(
            formulas=(("at_goal", _at(self.goal)),),
            guards=tuple((a, f"{CRASH_VAR}=0 & !at_goal") for a in self.actions),
        )


@dataclass(frozen=True)
class SafeGoal:
    """Labels `"goal"` (there and not crashed) and `"crash"`, reward, property."""

    actions: tuple[str, ...]

    def fragment(self) -> Fragment:
        return Fragment(
            labels=(("goal", f"at_goal & {CRASH_VAR}=0"), (CRASH_LABEL, f"{CRASH_VAR}=1")),
            rewards=tuple(RewardItem("moves", a, "true", "1") for a in self.actions),
            properties=(GOAL_PROPERTY,),
        )


def policy_model(
    parts: Sequence[Part | Fragment], header: list[str], name: str, meta: dict
) -> PrismModel:
    """A policy model from its parts: objective and reward as `assemble` writes them."""
    program = assemble(parts, header=header)
    return PrismModel(
        name=name,
        text=program.render(),
        objective=program.properties[0],
        extra_properties=tuple(program.properties[1:]),
        position=PositionOf(LEAN_NAMES),
        move_actions=tuple(a for a in program.actions if a != HALT),
        variables=tuple(v.name for v in program.variables),
        meta=meta,
    )


def _header(world: World, what: str, start: Index3, goal: Index3) -> list[str]:
    return [
        *model_header(world, f"{what} model", start, goal),
        'objective: Pmax=? [ F "goal" ]; then, among the choices that keep it, the fewest',
        'expected moves until "goal" or "crash" (computed by verifly on the max-prob sub-MDP)',
    ]


def build_wind_model(
    world: World,
    *,
    success: float,
    drift: str = "perpendicular",
    direction: Index3 | None = None,
    start: Index3 | None = None,
    name: str = "wind_model",
) -> PrismModel:
    """The wind model of `world` from `start` (default: the world's start)."""
    start = _point(start if start is not None else world.start_index)
    goal = world.goal_index
    boxes = tuple(blocked_boxes(world))
    moving = WindMovement(world.shape, start, goal, boxes, success, drift, direction)
    actions = tuple(m.action for m in MOVES if world.shape[m.axis] > 1)
    parts: list[Part] = [moving, SafeGoal(actions)]
    header = _header(world, f"wind (success {success:g}, {drift} drift)", start, goal)
    return policy_model(
        parts,
        header,
        name,
        {"kind": "wind", "encoding": "wind", "start": start, "goal": goal},
    )


def build_prob_drone_model(
    world: World,
    *,
    route: Sequence[Index3],
    p_advance: float,
    p_hover: float,
    p_drift: float,
    safety_distance: int = 0,
    start: Index3 | None = None,
    encoding: str = "progress",
    name: str = "prob_drone_model",
) -> PrismModel:
    """The model of our drone and one other drone moving at random (see the module doc)."""
    if encoding not in PROB_ENCODINGS:
        raise ValueError(f"unknown encoding {encoding!r} (choose from {', '.join(PROB_ENCODINGS)})")
    start = _point(start if start is not None else world.start_index)
    goal = world.goal_index
    points = tuple(_point(p) for p in route)
    free = (~world.blocked).tolist()
    chain = drone_chain(points, free, world.shape, p_advance, p_hover, p_drift)
    actions = tuple(a for a, _ in OUR_ACTIONS)
    crashed = max(abs(a - b) for a, b in zip(start, points[0], strict=True)) <= safety_distance
    parts: list[Part] = [
        GridMovement(world.shape, start),
        BlockedTargets(tuple(blocked_boxes(world)), world.shape),
        WaitAndHalt(),
        OtherDroneChain(
            points,
            tuple(tuple(o) for o in chain),
            world.shape,
            safety_distance,
            actions,
            encoding == "product",
            crashed,
        ),
        Running(actions, goal),
        SafeGoal(actions),
    ]
    header = _header(world, f"probabilistic other drone, {encoding} encoding", start, goal)
    return policy_model(
        parts,
        header,
        name,
        {"kind": "prob_drone", "encoding": encoding, "start": start, "goal": goal},
    )
