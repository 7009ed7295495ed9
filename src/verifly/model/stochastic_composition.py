"""One PRISM program for any mix of battery, cost areas, known / probabilistic drones, wind.

Each feature stays the module it is on its own (`model.battery`, `model.costs`,
`model.known_drone`, `model.stochastic`), and PRISM's synchronous composition does the
rest: every time-consuming action (the six moves, `[wait]`, `[noop]`) is one step of
every module that knows it.

Deterministic missions (no wind, no probabilistic drone) are `mission.build_mission_model`
unchanged: fewest time steps, `R{"time"}min=? [ F "goal" ]`, the battery a guard.

Stochastic missions (wind and/or probabilistic drones, with any of the others) are built
here; objective `Pmax=? [ F "goal" ]`, then the fewest expected time steps among the
policies that attain it (`engines.storm.policy`; its reward is called `"moves"`, and here
it counts every time step: moves, drifts, waits and owed `[noop]`s).

* **The drone** (`drone`: `x, y, z`, crash flag `c`, and the cost-area counter `w` when
  there are cost areas) may only command a move into a free grid point. With wind the
  move succeeds with `success` and otherwise drifts (perpendicular or downwind, as
  `model.stochastic.WindMovement`), from where it was; a drift off the grid or into an
  obstacle is a crash. The wait counter lives here, not in its own module, because the
  point that owes waits is the one *reached*, known only inside the drone's branch.
  Hovering (`[wait]`, `[noop]`) is not blown by the wind.
* **Cost areas**: entering a point sets `w` to its wait steps (`wait_<move>` formulas of
  `model.costs`, per branch); while `w>0` only `[noop]` is enabled, counting it down.
* **Known drones**: the clock module and position formulas of `model.known_drone`; its
  conflict formulas `near_<action>` (the step ends within the safety distance of the
  drone's next point, or swaps with it) set `c` on the branch that causes it. Here a
  conflict is an outcome that fails the mission, not a guard: with drifts the drone
  cannot always keep away.
* **Probabilistic drones** (module `other<j>`, progress `k<j>`): the chain of
  `model.stochastic.drone_chain`, stepping with every time action. With wind their
  point `q<j>x, q<j>y, q<j>z` is kept (the product encoding), because our new point is
  random too and a crash (`near_p<j>`: within the safety distance after the step) needs
  both; it is then a formula of the state. Without wind only `k<j>` is kept (the
  `progress` encoding: their point is drawn inside the step, exact since it is drawn
  afresh every step) and the module sets a hit flag `h<j>` from our action's target.
* **Battery**: `model.battery` on every time action, so it counts every move, drift,
  wait and noop; at `b=0` away from the goal only `[halt]` is left (the run has failed).
  Arriving with `b=0` counts as arrived, as in the deterministic model.

`"goal"` is at the goal and not crashed; `"crash"` is a crash or conflict. At the goal,
after a crash, or with an empty battery the only command is `[halt]` (no cost), so no
state deadlocks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from fractions import Fraction

from verifly.model.battery import BATTERY_VAR, Battery
from verifly.model.costs import NOOP, CostArea, CostAreas
from verifly.model.encodings import blocked_boxes, model_header
from verifly.model.known_drone import WAIT, KnownDrone, KnownDrones
from verifly.model.parts import LEAN_NAMES, MOVE_ACTIONS, MOVES, Move
from verifly.model.prism_model import PrismModel
from verifly.model.probabilities import exact, prob_text
from verifly.model.program import Command, Fragment, Module, Part, RewardItem, Variable
from verifly.model.regions import IndexBox, box_condition
from verifly.model.stochastic import (
    GOAL_PROPERTY,
    HALT,
    Outcome,
    drift_moves,
    off_formula,
    policy_model,
)
from verifly.world import Index3, World

CRASH_VAR = "c"
WAIT_VAR = "w"
# The grid step of each move; [wait] and [noop] do not move.
SHIFTS: dict[str, Index3] = {
    m.action: (
        m.delta if m.axis == 0 else 0,
        m.delta if m.axis == 1 else 0,
        m.delta if m.axis == 2 else 0,
    )
    for m in MOVES
}


@dataclass(frozen=True)
class ProbDrone:
    """A probabilistic drone's chain (`drone_chain`) and its safety distance."""

    route: tuple[Index3, ...]
    chain: tuple[tuple[Outcome, ...], ...]
    safety_distance: int
    name: str = ""
    progress: int = 0  # the route index it has reached when the plan starts


@dataclass(frozen=True)
class Wind:
    success: float
    drift: str = "perpendicular"
    direction: Index3 | None = None


def _shifted(move: Move) -> str:
    v = LEAN_NAMES[move.axis]
    return f"{v}{'+' if move.delta > 0 else '-'}1"


@dataclass(frozen=True)
class ComposedDrone:
    """The drone module of a stochastic composition (see the module doc)."""

    shape: Index3
    start: Index3
    goal: Index3
    boxes: tuple[IndexBox, ...]
    wind: Wind | None
    wait_formulas: frozenset[str]  # the `wait_<move>` formulas that exist (cost areas)
    max_wait: int  # 0: no cost areas
    known: bool  # known drones: `near_<action>` formulas exist
    crashed_at_start: bool
    prob_drones: tuple[ProbDrone, ...]
    battery: bool
    hover: bool  # [wait] exists (other drones)

    def _branch(self, d: Move, commanded: bool) -> str:
        """The update of a step along `d` (the commanded move, or a drift)."""
        off = None if commanded else f"off_{d.action}"
        parts = []
        for k, v in enumerate(LEAN_NAMES):
            if k == d.axis:
                parts.append(
                    f"({v}'={_shifted(d)})" if off is None else f"({v}'={off} ? 0 : {_shifted(d)})"
                )
            elif off is not None:
                parts.append(f"({v}'={off} ? 0 : {v})")
        bad = [b for b in (off, f"near_{d.action}" if self.known else None) if b]
        if bad:
            parts.append(f"({CRASH_VAR}'=({' | '.join(bad)}) ? 1 : 0)")
        if self.max_wait:  # the waits owed at the point reached (none after a crash)
            owed = f"wait_{d.action}" if f"wait_{d.action}" in self.wait_formulas else "0"
            if off is not None and owed != "0":
                owed = f"{off} ? 0 : {owed}"
            parts.append(f"({WAIT_VAR}'={owed})")
        return " & ".join(parts)

    def _hover(self, action: str, update: str) -> str:
        parts = [update] if update else []
        if self.known:
            parts.append(f"({CRASH_VAR}'=near_{action} ? 1 : 0)")
        return " & ".join(parts) or "true"

    def fragment(self) -> Fragment:
        formulas = [
            ("at_goal", " & ".join(f"{n}={c}" for n, c in zip(LEAN_NAMES, self.goal, strict=True)))
        ]
        formulas += [(f"off_{m.action}", off_formula(m, self.shape, self.boxes)) for m in MOVES]
        crash = " | ".join(
            [f"{CRASH_VAR}=1", *(f"near_p{j}" for j in range(1, len(self.prob_drones) + 1))]
        )
        formulas += [("crashed", crash), ("stopped", "crashed | at_goal")]
        variables = [
            Variable(n, 0, s - 1, p)
            for n, s, p in zip(LEAN_NAMES, self.shape, self.start, strict=True)
        ]
        variables.append(Variable(CRASH_VAR, 0, 1, int(self.crashed_at_start)))
        ready = "!stopped" + (f" & {WAIT_VAR}=0" if self.max_wait else "")
        if self.max_wait:
            variables.append(Variable(WAIT_VAR, 0, self.max_wait, 0))
        commands = []
        for m in MOVES:
            if self.shape[m.axis] == 1:
                commands.append(Command(m.action, "false"))  # known to every module: never
                continue
            branches: list[tuple[Fraction, Move]] = [(Fraction(1), m)]
            if self.wind is not None:
                success = exact(self.wind.success)
                drifts = drift_moves(m, self.shape, self.wind.drift, self.wind.direction)
                rest = 1 - success
                if rest > 0 and drifts:
                    branches = [(success, m)]
                    for d in drifts:
                        if d == m:
                            branches[0] = (branches[0][0] + rest / len(drifts), m)
                        else:
                            branches.append((rest / len(drifts), d))
            if len(branches) == 1:
                update = self._branch(m, True)
            else:
                update = " + ".join(
                    f"{prob_text(p)} : {self._branch(d, d == m)}" for p, d in branches
                )
            commands.append(Command(m.action, f"{ready} & !off_{m.action}", update))
        if self.hover:
            commands.append(Command(WAIT, ready, self._hover(WAIT, "")))
        if self.max_wait:
            commands.append(
                Command(
                    NOOP,
                    f"!stopped & {WAIT_VAR}>0",
                    self._hover(NOOP, f"({WAIT_VAR}'={WAIT_VAR}-1)"),
                )
            )
        halt = "stopped" + (f" | {BATTERY_VAR}=0" if self.battery else "")
        commands.append(Command(HALT, halt))
        wind = (
            f"a move succeeds with {self.wind.success:g}, else drifts ({self.wind.drift})"
            if self.wind
            else "moves are exact"
        )
        return Fragment(
            comment=f"The drone: {wind}; off_<move>: that step leaves the grid or hits an "
            f"obstacle (a crash when drifted, not commandable); {CRASH_VAR}: crashed or in "
            "conflict with a known drone.",
            formulas=tuple(formulas),
            modules=(Module("drone", tuple(variables), tuple(commands)),),
        )


@dataclass(frozen=True)
class ProbDroneModule:
    """Probabilistic drone `j` (module `other<j>`), one step per time action of ours.

    `track_position` (with wind): progress `k<j>` and its point `q<j>x..z`; `near_p<j>`
    is a formula of the state. Without wind our step is exact, so, as in the `progress`
    encoding of `model.stochastic`, only `k<j>` is kept and the module sets its own hit
    flag `h<j>` per branch from our action's target: their point is drawn inside the step.
    """

    index: int
    drone: ProbDrone
    shape: Index3
    actions: tuple[str, ...]
    track_position: bool
    start: Index3

    def fragment(self) -> Fragment:
        j, d = self.index, self.drone
        k, h, sd = f"k{j}", f"h{j}", d.safety_distance
        here = d.route[d.progress]
        variables = [Variable(k, 0, len(d.route) - 1, d.progress)]
        if self.track_position:
            variables += [
                Variable(f"q{j}{v}", 0, s - 1, c)
                for v, s, c in zip(LEAN_NAMES, self.shape, here, strict=True)
            ]
            near = " & ".join(f"{v}-q{j}{v}<={sd} & q{j}{v}-{v}<={sd}" for v in LEAN_NAMES)
        else:
            hit_now = max(abs(a - b) for a, b in zip(self.start, here, strict=True)) <= sd
            variables.append(Variable(h, 0, 1, int(hit_now)))
            near = f"{h}=1"
        commands = []
        for action in self.actions:
            shift = SHIFTS.get(action, (0, 0, 0))
            for kk, outcomes in enumerate(d.chain):
                branches = []
                for o in outcomes:
                    up = [f"({k}'={o.k})"] if o.k != kk else []
                    if self.track_position:
                        up += [f"(q{j}{v}'={c})" for v, c in zip(LEAN_NAMES, o.at, strict=True)]
                    else:
                        hit = self._hit(shift, o.at)
                        up.append(f"({h}'=1)" if hit == "true" else f"({h}'=0)" if hit ==
                                  "false" else f"({h}'=({hit}) ? 1 : 0)")  # fmt: skip
                    branches.append((o.p, " & ".join(up) or "true"))
                text = (
                    branches[0][1]
                    if len(branches) == 1
                    else " + ".join(f"{prob_text(p)} : {u}" for p, u in branches)
                )
                commands.append(Command(action, f"{k}={kk}", text))
        where = f"its point q{j}x, q{j}y, q{j}z" if self.track_position else f"hit flag {h}"
        return Fragment(
            comment=f"Probabilistic drone {d.name or j}: progress {k} on its {len(d.route)}-point "
            f"route, {where}; near_p{j}: within {sd} of it after a step.",
            formulas=((f"near_p{j}", near),),
            modules=(Module(f"other{j}", tuple(variables), tuple(commands)),),
        )

    def _hit(self, shift: Index3, at: Index3) -> str:
        """Our point after a step by `shift` is within the safety distance of `at`."""
        sd = self.drone.safety_distance
        box = IndexBox((at[0] - sd, at[1] - sd, at[2] - sd), (at[0] + sd, at[1] + sd, at[2] + sd))
        domains = [(0, n - 1) for n in self.shape]
        return box_condition(LEAN_NAMES, box, domains, list(shift))


@dataclass(frozen=True)
class Outcomes:
    """Labels `"goal"` and `"crash"`, the time-step reward (`"moves"`), the property."""

    actions: tuple[str, ...]

    def fragment(self) -> Fragment:
        return Fragment(
            labels=(("goal", "at_goal & !crashed"), ("crash", "crashed")),
            rewards=tuple(RewardItem("moves", a, "true", "1") for a in self.actions),
            properties=(GOAL_PROPERTY,),
        )


def _formulas_only(fragment: Fragment) -> Fragment:
    """A feature's formulas without its module and guards (the drone module owns `w`)."""
    return Fragment(comment=fragment.comment, formulas=fragment.formulas)


@dataclass(frozen=True)
class Composition:
    """What a stochastic composition is made of: where our drone starts and each feature."""

    start: Index3
    wind: Wind | None
    areas: Sequence[CostArea]
    known: Sequence[KnownDrone]
    prob: Sequence[ProbDrone]
    battery: tuple[int, int] | None  # (capacity, level)
    start_step: int = 0


def stochastic_program_parts(world: World, c: Composition) -> list[Part | Fragment]:
    """The parts of a stochastic composition, in assembly order."""
    start, wind, areas, known, prob = c.start, c.wind, c.areas, c.known, c.prob
    battery, start_step = c.battery, c.start_step
    hover = bool(known or prob)
    actions = (*MOVE_ACTIONS, *((WAIT,) if hover else ()), *((NOOP,) if areas else ()))
    parts: list[Part | Fragment] = []
    wait_names: frozenset[str] = frozenset()
    max_wait = 0
    if areas:
        costs = CostAreas(tuple(areas), world.shape).fragment()
        wait_names = frozenset(n for n, _ in costs.formulas)
        max_wait = max(a.wait_steps for a in areas)
        parts.append(_formulas_only(costs))
    crashed = False
    if known:
        clock = KnownDrones(
            tuple(known), start_step, actions=(*MOVE_ACTIONS, *((NOOP,) if areas else ()))
        )
        parts.append(replace(clock.fragment(), guards=()))
        crashed = any(d.too_close(start, start_step) for d in known)
    parts.append(
        ComposedDrone(
            world.shape,
            start,
            world.goal_index,
            tuple(blocked_boxes(world)),
            wind,
            wait_names,
            max_wait,
            bool(known),
            crashed,
            tuple(prob),
            battery is not None,
            hover,
        )  # fmt: skip
    )
    parts += [
        ProbDroneModule(j, d, world.shape, actions, wind is not None, start)
        for j, d in enumerate(prob, 1)
    ]
    if battery is not None:
        parts.append(Battery(battery[0], battery[1], actions))
    parts.append(Outcomes(actions))
    return parts


def build_stochastic_composition(
    world: World,
    c: Composition,
    *,
    features: Sequence[str] = (),
    name: str = "composed_model",
) -> PrismModel:
    """The stochastic composition as a `PrismModel` (objective Pmax; see the module doc)."""
    parts = stochastic_program_parts(world, c)
    start, battery = c.start, c.battery
    header = [
        *model_header(world, "composed mission model", start, world.goal_index),
        f"features: {', '.join(features) or 'none'}",
        f"objective: {GOAL_PROPERTY}; then, among the choices that keep it, the fewest "
        'expected time steps (reward "moves": 1 per move, drift, wait or noop)',
    ]
    meta = {"kind": "composed", "encoding": "lean", "start": start,
              "goal": world.goal_index, "start_step": c.start_step,
              "battery_level": battery[1] if battery else None, "features": tuple(features)}  # fmt: skip
    return policy_model(parts, header, name, meta)
