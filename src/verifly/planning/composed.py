"""Plan any mix of battery, cost areas, known and probabilistic drones and wind.

`plan_composed` solves the mission's one PRISM program (`model.composed`) and says
what its value is the value of:

* deterministic missions (no wind, no probabilistic drone): the fewest time steps
  subject to the battery (`planning.schedule` on the lean text model, so the
  file solved is the file written); the result has the path and its schedule;
* stochastic missions: the policy of maximal probability of reaching the goal with
  charge left, without a crash or a conflict, then the fewest expected time steps among
  the policies that attain it (`engines.storm.policy` on the written file: Pmax, then
  Rmin on the max-probability sub-MDP). The result has the policy over every state the
  policy can reach, Pmax, the policy's own probability and expected time steps, and the
  likeliest run as a path.

A battery that cannot reach the goal is said, with the shortfall, as an unreachable
plan with `battery_limited` (`require_reachable` raises it as `UnreachableGoal`, exit 3).
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, SupportsFloat, SupportsIndex, TypedDict

from verifly.engines.base import Engine, PrismModel, TextPolicy
from verifly.errors import EngineUnavailable, UnreachableGoal
from verifly.model.composed import build_composed_model, describe, objective, objective_text
from verifly.model.costs import wait_steps_at
from verifly.model.features import Mission
from verifly.model.missions import cost_areas_of
from verifly.planning.common import ned_path
from verifly.planning.result import MAX_PROBABILITY, PolicyPlan
from verifly.scenario import Scenario
from verifly.triples import index3
from verifly.world import Index3, World

PolicyRow = tuple[Mapping[str, int], str]  # (state valuation, action to take there)


class _Shared(TypedDict):
    """The `ComposedPlan` fields every route fills the same way."""

    objective: str
    objective_text: str
    stochastic: bool
    features: tuple[str, ...]
    description: tuple[str, ...]
    start: Index3
    goal: Index3


class _Where(TypedDict):
    """Where a re-plan stands: `plan`'s `start`, `start_step` and `progress`."""

    start: Index3
    start_step: int
    progress: Sequence[int] | None


@dataclass(frozen=True)
class ComposedPlan:
    """The answer for one mission; `value` is the value of `objective`.

    Deterministic: `value` = `time_steps` (inf when unreachable), `path` with `waits`
    after and arrival step `times` at each point, `battery_left`. Stochastic: `value` =
    `pmax`; `probability` and `expected_time_steps` are the returned policy's own (on its
    induced chain); `policy` maps every state it reaches to an action; `path` is the
    likeliest run, one point per time step.
    """

    reachable: bool
    objective: str
    objective_text: str
    value: float
    stochastic: bool
    features: tuple[str, ...]
    description: tuple[str, ...]
    model_file: str
    engine: str
    states: int
    transitions: int
    precision: str
    timings: Mapping[str, float]
    start: Index3
    goal: Index3
    path: tuple[Index3, ...] = ()
    message: str = ""
    battery_limited: bool = False
    waits: tuple[int, ...] = ()
    times: tuple[int, ...] = ()
    time_steps: int | None = None
    battery_left: int | None = None
    policy: tuple[PolicyRow, ...] = ()
    pmax: float | None = None
    probability: float | None = None
    expected_time_steps: float | None = None
    extra: Mapping[str, object] = field(default_factory=dict)

    def action_at(self, valuation: Mapping[str, int]) -> str | None:
        """The policy's action in a state, None if the policy never reaches it.

        Storm leaves out of its states the variables no command changes (a flat grid's
        `z`, say), so a row matches when each of its variables has the given value.
        """
        for row, action in self.policy:
            if all(k in valuation and int(valuation[k]) == v for k, v in row.items()):
                return action
        return None

    def require_reachable(self) -> ComposedPlan:
        """The plan itself, or `UnreachableGoal` (exit 3) with the plan's reason."""
        if not self.reachable:
            raise UnreachableGoal(self.message or "the goal cannot be reached")
        return self

    def to_dict(self) -> dict[str, object]:
        em = self.expected_time_steps
        return {
            "reachable": self.reachable,
            "objective": self.objective,
            "objective_text": self.objective_text,
            "value": self.value if math.isfinite(self.value) else None,
            "stochastic": self.stochastic,
            "features": list(self.features),
            "description": list(self.description),
            "model_file": self.model_file,
            "engine": self.engine,
            "states": self.states,
            "transitions": self.transitions,
            "precision": self.precision,
            "timings": dict(self.timings),
            "start": list(self.start),
            "goal": list(self.goal),
            "path": [list(p) for p in self.path],
            "message": self.message,
            "battery_limited": self.battery_limited,
            "waits": list(self.waits),
            "times": list(self.times),
            "time_steps": self.time_steps,
            "battery_left": self.battery_left,
            "policy": [{"state": dict(v), "action": a} for v, a in self.policy],
            "pmax": self.pmax,
            "probability": self.probability,
            "expected_time_steps": em if em is not None and math.isfinite(em) else None,
        }


def _needs_policies(engine: Engine) -> Engine:
    """The engine itself when it declares policies (`capabilities.policies`), else
    EngineUnavailable saying why not."""
    if engine.capabilities.policies:
        return engine
    raise EngineUnavailable(
        f"a policy needs Storm (engine {engine.name!r} has no policy export); the written "
        "model still checks in PRISM: prism MODEL.pm -pf 'Pmax=? [ F \"goal\" ]'"
    )


def fewest_steps(world: World, mission: Mission, start: Index3) -> int | None:
    """Time steps of the fastest way with every move exact and no other drone: moves
    plus the cost areas' waits (a lower bound for every mission on this world)."""
    areas = cost_areas_of(world, mission.cost_areas)
    goal = world.goal_index
    best = {start: 0}
    heap = [(0, start)]
    while heap:
        d, p = heapq.heappop(heap)
        if p == goal:
            return d
        if d > best[p]:
            continue
        for axis in range(3):
            for delta in (-1, 1):
                q = list(p)
                q[axis] += delta
                t: Index3 = (q[0], q[1], q[2])
                if not world.grid.contains(t) or not world.is_free(t):
                    continue
                nd = d + 1 + (0 if t == goal else wait_steps_at(areas, t))
                if nd < best.get(t, math.inf):
                    best[t] = nd
                    heapq.heappush(heap, (nd, t))
    return None


def plan_composed(
    world: World,
    mission: Scenario | Mission,
    *,
    engine: Engine,
    workdir: Path,
    start: Index3 | None = None,
    battery_level: int | None = None,
    start_step: int = 0,
    progress: Sequence[int] | None = None,
    timeout: float = 120.0,
) -> ComposedPlan:
    """Plan the mission on `world` from `start` (default: the world's start), see the doc.

    A re-plan says where it stands: `battery_level` (default: full), `start_step` (the
    known drones' clock) and `progress` (each probabilistic drone's route index).
    """
    t0 = time.perf_counter()
    c = mission if isinstance(mission, Mission) else Mission.from_scenario(mission)
    s = index3(world.start_index if start is None else start)
    level = battery_level
    if c.battery is not None and level is None:
        level = c.battery.capacity
    common = _Shared(
        objective=objective(c), objective_text=objective_text(c), stochastic=c.stochastic,
        features=c.names, description=tuple(describe(c, world, battery_level=level)),
        start=s, goal=world.goal_index,
    )  # fmt: skip
    if not c.stochastic:
        return _deterministic(world, c, s, battery_level, start_step, engine, Path(workdir),
                              timeout, common)  # fmt: skip
    model = build_composed_model(world, c, start=s, battery_level=battery_level,
                                 start_step=start_step, progress=progress)  # fmt: skip
    model_path, _ = model.write(Path(workdir))
    solver = _needs_policies(engine)
    generate = time.perf_counter() - t0
    blocked = [what for what, p in (("start", s), ("goal", world.goal_index))
               if not world.is_free(p)]  # fmt: skip
    if blocked:
        return ComposedPlan(
            reachable=False, value=0.0, model_file=str(model_path), engine=solver.name,
            states=0, transitions=0, precision="", pmax=0.0, probability=0.0,
            timings={"generate": generate, "total": time.perf_counter() - t0},
            message=f"{' and '.join(blocked)} inside an obstacle: nothing to check", **common,
        )  # fmt: skip
    out = solver.solve_policy(model, workdir=Path(workdir), timeout=max(1e-3, timeout - generate))
    message, limited = "", False
    if not float(out.pmax) > 0.0:
        message = "the goal cannot be reached safely"
        if c.battery is not None:
            where = _Where(start=s, start_step=start_step, progress=progress)
            shortfall = _battery_shortfall(world, c, where, level, solver, Path(workdir),
                                           timeout, t0)  # fmt: skip
            message, limited = shortfall or (message, False)
    timings = {k: float(v) for k, v in out.timings.items()}
    timings["generate"] = generate
    timings["total"] = time.perf_counter() - t0
    return _stochastic_plan(out, s, str(model_path), solver.name, timings, message, limited,
                            common)  # fmt: skip


def _stochastic_plan(
    out: TextPolicy,
    s: Index3,
    model_file: str,
    engine: str,
    timings: dict[str, float],
    message: str,
    limited: bool,
    common: Mapping[str, Any],
) -> ComposedPlan:
    """The plan of the engine's policy on the composed model (`value` is its Pmax)."""
    pmax = float(out.pmax)
    reachable = pmax > 0.0
    run = out.run if out.run_reaches_goal else []
    return ComposedPlan(
        reachable=reachable,
        value=pmax,
        model_file=model_file,
        engine=engine,
        states=int(out.states),
        transitions=int(out.transitions),
        precision=str(out.precision),
        timings=timings,
        path=tuple(_point(v, s) for v in run),
        message=message,
        battery_limited=limited,
        policy=tuple((dict(v), str(a)) for v, a in out.policy) if reachable else (),
        pmax=pmax,
        probability=float(out.probability),
        expected_time_steps=float(out.expected_moves) if reachable else None,
        extra={
            "tie": out.tie,
            "pmax_precision": out.pmax_precision,
            "rmin": out.rmin,
            "choices": out.choices,
            "kept_choices": out.kept_choices,
        },
        **common,
    )


def _point(valuation: Mapping[str, int], start: Index3) -> Index3:
    """The drone's point in a state; Storm leaves out a variable no command changes."""
    x, y, z = (int(valuation.get(n, c)) for n, c in zip("xyz", start, strict=True))
    return (x, y, z)


def _battery_shortfall(
    world: World,
    c: Mission,
    where: _Where,
    level: int | None,
    solver: Engine,
    workdir: Path,
    timeout: float,
    t0: float,
) -> tuple[str, bool] | None:
    """Why the goal is out of reach on the battery, if it is reachable without it.

    `where`: the plan's `start`, `start_step` and `progress`.
    """
    free = build_composed_model(world, c.without_battery(), name="composed_model_no_battery",
                                **where)  # fmt: skip
    left = max(1e-3, timeout - (time.perf_counter() - t0))
    other = solver.solve_policy(free, workdir=workdir, timeout=left)
    if float(other.pmax) <= 0.0:
        return None
    assert c.battery is not None
    need = fewest_steps(world, c, where["start"])
    have = f"the battery has {level} (capacity {c.battery.capacity})"
    if need is not None and level is not None and need > level:
        return (f"goal out of reach on the battery: the fastest way takes {need} time steps, "
                f"{have}"), True  # fmt: skip
    return (
        f"goal out of reach on the battery: {have}; without it the goal is reached with "
        f"probability {float(other.pmax):.6g} (at least {need} time steps), but not "
        "within the charge once the other drones or the drifts are counted",
        True,
    )


def _deterministic(
    world: World,
    c: Mission,
    s: Index3,
    battery_level: int | None,
    start_step: int,
    engine: Engine,
    workdir: Path,
    timeout: float,
    common: _Shared,
) -> ComposedPlan:
    """The fewest time steps on the lean text model (`planning.schedule`), so the file
    written is the file solved."""
    from verifly.planning import schedule

    plan = schedule.plan(
        world, c, start=s if s != world.start_index else None,
        battery_level=battery_level, start_step=start_step, engine=engine,
        workdir=workdir, timeout=timeout,
    )  # fmt: skip
    steps = plan.time_steps if plan.reachable else None
    return ComposedPlan(
        reachable=plan.reachable,
        value=float(steps) if steps is not None else math.inf,
        model_file=plan.model_file,
        engine=plan.engine,
        states=plan.states,
        transitions=plan.transitions,
        precision=plan.precision,
        timings=dict(plan.timings),
        path=tuple(plan.path),
        message=plan.message,
        battery_limited=plan.battery_limited,
        waits=tuple(plan.waits),
        times=tuple(plan.times),
        time_steps=steps,
        battery_left=plan.battery_left,
        pmax=1.0 if plan.reachable else 0.0,
        probability=1.0 if plan.reachable else 0.0,
        expected_time_steps=float(steps) if steps is not None else None,
        **common,
    )


def model_of(world: World, mission: Mission) -> PrismModel:
    """The composed model of `mission` from the world's start (what a cross-check solves)."""
    return build_composed_model(world, mission)


def plan_policy(
    world: World,
    mission: Mission,
    engine: Engine,
    *,
    start: Index3 | None,
    battery_level: int | None,
    workdir: Path,
    timeout: float,
    start_step: int = 0,
    progress: Sequence[int] | None = None,
) -> PolicyPlan:
    """The front door's answer for a stochastic mission that combines features
    (`model.missions.stochastic_unsupported` names them): the composed model's policy as
    a `PolicyPlan` of kind "composed".

    Its policy is over the whole composed state (charge, the known drones' clock, each
    probabilistic drone's point or progress, wait counters), so it is kept as rows of
    (state, action) in `extra["state_policy"]`; `policy` (grid point to next point) is
    empty; `controller.strategies.composed` flies it. `start_step` (a re-plan's time step)
    starts the known drones' clock and is kept in `extra`; `progress` places each
    probabilistic drone on its route.
    """
    p = plan_composed(world, mission, engine=engine, workdir=workdir, start=start,
                      battery_level=battery_level, start_step=start_step,
                      progress=progress, timeout=timeout)  # fmt: skip
    path = p.path if p.reachable else ()
    return PolicyPlan(
        reachable=p.reachable, path=path, path_ned=ned_path(world, path), engine=p.engine,
        states=p.states, transitions=p.transitions, timings=dict(p.timings),
        model_file=p.model_file, precision=p.precision, encoding="composed",
        kind="composed", start=p.start, goal=p.goal, value=float(p.pmax or 0.0),
        objective=MAX_PROBABILITY, message=p.message,
        probability=float(p.probability or 0.0), expected_moves=p.expected_time_steps,
        time_steps=len(path) - 1 if path else None, pmax=float(p.pmax or 0.0),
        tie=_float(p.extra.get("tie")), pmax_precision=_float(p.extra.get("pmax_precision")),
        features=p.features,
        extra={"description": list(p.description), "start_step": start_step,
               "state_policy": [{"state": dict(v), "action": a} for v, a in p.policy],
               **{k: v for k, v in p.extra.items() if k not in ("tie", "pmax_precision")}},
    )  # fmt: skip


def _float(v: object) -> float | None:
    """A number the engine put in `extra` (None if it did not), as a float."""
    if v is None:
        return None
    if not isinstance(v, str | SupportsFloat | SupportsIndex):  # what float() takes
        raise TypeError(f"expected a number, got {v!r}")
    return float(v)
