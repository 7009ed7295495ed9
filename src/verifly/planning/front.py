"""The front door: `plan(world, mission, engine)` and `check(...)` beside it.

`choose` is the one place that decides, from the mission's features, the engine and the
encoding asked for, which model is checked and for which objective:

* no feature: the plain model, fewest moves (`path`);
* battery, cost areas, known drones: the mission model, fewest time steps (`schedule`);
* wind or a probabilistic drone: the MDP, max probability then fewest expected time
  steps (`policy`).

Each on the PRISM text (any engine) or, with Storm, on numpy-built models (`explicit`;
`auto` picks it where it applies). `kind_of` is the feature half of that choice, and
`model_of` the lean text of the chosen model (what a cross-check solves). Re-planning
from a point is the same call with `start` (and `step`, `battery_level` for a schedule).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from verifly.engines.base import Engine, PrismModel
from verifly.errors import EngineError, InputError
from verifly.model import build_model
from verifly.model.features import Mission
from verifly.model.missions import (
    build_mission_model,
    build_stochastic_model,
    stochastic_unsupported,
)
from verifly.planning import checks, composed, policy, schedule
from verifly.planning import path as paths
from verifly.planning.result import (
    MAX_PROBABILITY,
    MIN_MOVES,
    MIN_TIME_STEPS,
    MIN_TIME_STEPS_BATTERY,
    CheckResult,
    Plan,
)
from verifly.world import Index3, World

Kind = Literal["path", "schedule", "policy"]


@dataclass(frozen=True)
class Route:
    """What `plan` will do: the plan's kind, the encoding it checks, the objective."""

    kind: Kind
    encoding: str  # lean | seed | explicit (| progress | product for a policy's text)
    objective: str

    @property
    def explicit(self) -> bool:
        return self.encoding == "explicit"


def auto_encoding(engine: Engine) -> str:
    """The encoding `auto` stands for: numpy-built models where the engine declares the
    grid route (`capabilities.explicit_routes`), lean text otherwise. A wrapper passes its
    engine's declaration through, so it takes the same route."""
    return "explicit" if "grid" in engine.capabilities.explicit_routes else "lean"


def kind_of(mission: Mission) -> Kind:
    """The kind of plan a mission needs, from its features alone."""
    if mission.stochastic:
        return "policy"
    return "path" if mission.empty else "schedule"


def model_of(world: World, mission: Mission) -> PrismModel:
    """The PRISM text (lean) of the model `plan` checks for `mission` from the world's
    start: what a cross-check solves with every engine."""
    kind = kind_of(mission)
    if kind == "policy" and stochastic_unsupported(mission):
        return composed.model_of(world, mission)
    if kind == "policy":
        return build_stochastic_model(world, mission)[0]
    if kind == "schedule":
        return build_mission_model(world, mission)
    return build_model(world, encoding="lean")


def choose(
    mission: Mission, engine: Engine, *, encoding: str = "auto", battery_level: int | None = None
) -> Route:
    """The model and objective for `mission` on `engine` (InputError for what cannot be)."""
    from verifly.engines.resolve import mission_needs

    # The engine's declaration decides the route: the explicit one where it declares the
    # numpy-built model that exists for these features, the text otherwise.
    explicit = engine.capabilities.route(mission_needs(mission, encoding)) == "explicit"
    kind = kind_of(mission)
    if kind == "policy":
        if stochastic_unsupported(mission):  # features combined: the composed model
            return Route("policy", "composed", MAX_PROBABILITY)
        if battery_level is not None:
            raise InputError("a battery level cannot be combined with wind / probabilistic drones")
        if explicit:
            return Route("policy", "explicit", MAX_PROBABILITY)
        text = encoding if encoding in ("progress", "product") else "progress"
        return Route("policy", text, MAX_PROBABILITY)
    if kind == "path":
        if battery_level is not None:
            raise ValueError("a battery level was given but the mission has no battery")
        chosen = ("explicit" if explicit else "lean") if encoding == "auto" else encoding
        if chosen == "explicit" and not explicit:
            raise EngineError(f"the explicit encoding needs the Storm engine, not {engine.name}")
        return Route("path", chosen, MIN_MOVES)
    objective = MIN_TIME_STEPS_BATTERY if mission.battery else MIN_TIME_STEPS
    if explicit:
        return Route("schedule", "explicit", objective)
    if encoding == "explicit":
        raise InputError(
            f"the explicit encoding has no {', '.join(mission.names)} with engine "
            f"{engine.name}; use the lean encoding"
        )
    if encoding not in ("auto", "lean"):  # the mission parts exist in the lean text only
        raise InputError(
            f"the {encoding} encoding has no {', '.join(mission.names)}; use the lean encoding"
        )
    return Route("schedule", "lean", objective)


def plan(
    world: World,
    mission: Mission | None,
    engine: Engine,
    *,
    start: Index3 | None = None,
    step: int = 0,
    battery_level: int | None = None,
    progress: Sequence[int] | None = None,
    encoding: str = "auto",
    workdir: Path,
    timeout: float = 120.0,
) -> Plan:
    """The optimal plan for `mission` in `world` from `start` (default: the world's start).

    `step` is the time step the plan starts at (the known drones' clock) and
    `battery_level` the charge left (default: full); both only mean something for a
    schedule or a composed policy; `progress` (each probabilistic drone's route index
    reached) only for a composed policy. The models are written to `workdir`. The result is a `Plan`: a
    `SchedulePlan` for battery / cost areas / known drones, a `PolicyPlan` for wind or a
    probabilistic drone (`choose` decides).
    """
    m = mission or Mission()
    route = choose(m, engine, encoding=encoding, battery_level=battery_level)
    workdir = Path(workdir)
    if route.kind == "policy":
        if route.encoding == "composed":
            return composed.plan_policy(
                world, m, engine, start=start, battery_level=battery_level,
                start_step=step, progress=progress, workdir=workdir, timeout=timeout,
            )  # fmt: skip
        if route.explicit:
            return policy.plan_explicit(
                world, m, start=start, engine=engine, workdir=workdir, timeout=timeout
            )
        return policy.plan_text(
            world, m, start=start, engine=engine, encoding=route.encoding,
            workdir=workdir, timeout=timeout,
        )  # fmt: skip
    if route.kind == "schedule":
        return schedule.plan(
            world, m, start=start, battery_level=battery_level, start_step=step,
            engine=engine, workdir=workdir, timeout=timeout, explicit=route.explicit,
        )  # fmt: skip
    kind = "basic" if start is None else "new_path"
    if route.explicit:
        return paths.plan_explicit(
            world, start=start, kind=kind, engine=engine, workdir=workdir, timeout=timeout
        )
    return paths.plan_text(
        world, start=start, kind=kind, engine=engine, encoding=route.encoding,
        workdir=workdir, timeout=timeout,
    )  # fmt: skip


def check(
    world: World,
    mission: Mission | None,
    engine: Engine,
    path: Sequence[Index3],
    *,
    waits: Sequence[int] | None = None,
    step: int = 0,
    battery_level: int | None = None,
    workdir: Path,
    timeout: float = 120.0,
) -> CheckResult:
    """Whether `path` (with `waits` after each point) can still be flown from its first
    point: the path's check model for a plain or policy mission, the schedule's (every
    feature on, from `step` on `battery_level`) for a battery / cost areas / known drones."""
    m = mission or Mission()
    if kind_of(m) != "schedule":
        return checks.check_path(world, path, engine=engine, workdir=Path(workdir),
                                 timeout=timeout)  # fmt: skip
    return checks.check_schedule(
        world, m, path, waits, battery_level=battery_level, start_step=step,
        engine=engine, workdir=Path(workdir), timeout=timeout,
    )  # fmt: skip
