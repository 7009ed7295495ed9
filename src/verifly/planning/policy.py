"""Policy plans, for worlds where moves are uncertain: wind, a randomly moving drone.

The mission's model (`verifly.model.missions.build_stochastic_model`) goes to Storm for
the lexicographic policy (`verifly.engines.storm.policy`, or on the explicit route
`verifly.engines.storm.explicit_policy`); the answer is a `PolicyPlan`:

* `probability`: that the drone, following `policy`, reaches the goal without crashing
  (into an obstacle after a drift, out of the grid, or within the safety distance of
  the other drone): the policy's own value on its induced Markov chain (Storm's sound
  solver). At most `pmax`, at least `pmax - tie * expected_moves`: probabilities within
  `tie` (relative) of the best in a state count as equal, or the policy would circle
  waiting for a favourable drift to gain 1e-7.
* `expected_moves`: among those policies, the fewest expected commands (moves, and
  waits for the other-drone model: one per time step) until the run ends at the goal,
  at a crash, or where the goal is out of reach.
* `policy`: what to do in every state the policy can reach (`result.next_move` reads
  it); the controller asks after every move from wherever the drone actually is, so a
  drift the model foresaw needs no re-plan. `path`: the likeliest run without a crash.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict, Unpack

from verifly.engines.base import Engine, PolicyResult, PrismModel
from verifly.errors import EngineUnavailable
from verifly.model.features import Mission
from verifly.model.missions import build_stochastic_model
from verifly.model.stochastic import drone_chain
from verifly.moves import ACTION_DELTAS
from verifly.planning.common import ned_path
from verifly.planning.result import PolicyKey, PolicyPlan
from verifly.world import Index3, World

if TYPE_CHECKING:
    from verifly.engines.storm.explicit_policy import RegionPolicy


class _Common(TypedDict):
    """The `PolicyPlan` fields both routes fill the same way."""

    encoding: str
    kind: str
    start: Index3
    goal: Index3
    route: tuple[Index3, ...]
    model_file: str
    features: tuple[str, ...]


def _pos(v: Mapping[str, int]) -> Index3:
    return (int(v["x"]), int(v["y"]), int(v["z"]))


def _start(model: PrismModel) -> Index3:
    start = model.meta["start"]
    if not isinstance(start, tuple | list) or len(start) != 3:
        raise ValueError(f"model {model.name} does not say where it starts")
    return (int(start[0]), int(start[1]), int(start[2]))


def _blocked(
    world: World, s: Index3, goal: Index3, mission: Mission, route: tuple[Index3, ...]
) -> str:
    blocked = [what for what, p in (("start", s), ("goal", goal)) if not world.is_free(p)]
    drone = mission.probabilistic_drones[0] if mission.probabilistic_drones else None
    if drone is not None and route:
        near = max(abs(a - b) for a, b in zip(s, route[0], strict=True))
        if near <= drone.safety_distance:
            blocked.append("start (within the other drone's safety distance)")
    return f"{' and '.join(blocked)} inside an obstacle: nothing to check" if blocked else ""


def _unreachable(
    message: str, engine: str, generate: float, t0: float, **common: Unpack[_Common]
) -> PolicyPlan:
    return PolicyPlan(
        reachable=False, probability=0.0, expected_moves=None, path=(), path_ned=(),
        engine=engine, states=0, transitions=0, precision="", value=0.0,
        timings={"generate": generate, "total": time.perf_counter() - t0},
        message=message, **common,
    )  # fmt: skip


def _needs_policies(engine: Engine) -> None:
    """The text route needs an engine that declares policies (`capabilities.policies`)."""
    if not engine.capabilities.policies:
        raise EngineUnavailable(
            f"policies need Storm (engine {engine.name!r} has no policy export); the written "
            "model still checks in PRISM: prism MODEL.pm -pf 'Pmax=? [ F \"goal\" ]'"
        )


def _steps(path: tuple[Index3, ...]) -> int | None:
    return len(path) - 1 if path else None


def plan_text(
    world: World,
    mission: Mission,
    *,
    start: Index3 | None,
    engine: Engine,
    encoding: str | None,
    workdir: Path,
    timeout: float,
) -> PolicyPlan:
    """The policy of maximal probability, then fewest expected commands, on the PRISM text.

    `encoding` chooses the other-drone encoding (`progress`, default, or `product`).
    """
    t0 = time.perf_counter()
    _needs_policies(engine)
    model, kind, route = build_stochastic_model(world, mission, start=start, encoding=encoding)
    s = _start(model)
    goal = world.goal_index
    generate = time.perf_counter() - t0
    common = _Common(
        encoding=str(model.meta["encoding"]), kind=kind, start=s, goal=goal, route=route,
        model_file=str(workdir / f"{model.name}.pm"), features=mission.names,
    )  # fmt: skip
    blocked = [what for what, p in (("start", s), ("goal", goal)) if not world.is_free(p)]
    if blocked:
        model.write(workdir)
        message = f"{' and '.join(blocked)} inside an obstacle: nothing to check"
        return _unreachable(message, engine.name, generate, t0, **common)
    out = engine.solve_policy(model, workdir=workdir, timeout=max(1e-3, timeout - generate))
    # Hovering shows as a repeated point: kept, it is one step of the likeliest run.
    run = [_pos(v) for v in out.run if v.get("c", 0) == 0]
    took = _timings(out.timings, generate, t0)
    return _policy_plan(
        world, out, engine.name, _controller_policy(out.policy, kind), tuple(run), took,
        out.precision, common,
    )  # fmt: skip


def _controller_policy(
    pairs: list[tuple[dict[str, int], str]], kind: str
) -> dict[PolicyKey, Index3]:
    """The next point for each state the text route's (valuation, action) pairs name,
    keyed by point (wind) or by (point, progress[, the other drone's point])."""
    policy: dict[PolicyKey, Index3] = {}
    for valuation, action in pairs:
        p = _pos(valuation)
        d = ACTION_DELTAS.get(action)
        if d is None:
            continue
        nxt = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
        if kind == "wind":
            key: PolicyKey = p
        elif "ox" in valuation:
            key = (p, int(valuation["k"]), (valuation["ox"], valuation["oy"], valuation["oz"]))
        else:
            key = (p, int(valuation["k"]))
        policy[key] = nxt
    return policy


def _timings(engine: Mapping[str, float], generate: float, t0: float) -> dict[str, float]:
    took = {k: float(v) for k, v in engine.items()}
    took["generate"] = generate + took.pop("bfs", 0.0)
    took["total"] = time.perf_counter() - t0
    return took


def _policy_plan(
    world: World,
    out: PolicyResult[Any, Any],
    engine: str,
    policy: Mapping[PolicyKey, Index3],
    run: tuple[Index3, ...],
    timings: dict[str, float],
    precision: str,
    common: Mapping[str, Any],
    *,
    shortfall: float | None = None,
    **extra: Any,
) -> PolicyPlan:
    """The plan of an engine's policy; `run` counts as the path where it reaches the goal."""
    probability = float(out.probability)
    reachable = probability > 0.0
    path = run if out.run_reaches_goal else ()
    return PolicyPlan(
        reachable=reachable, probability=probability, value=probability,
        expected_moves=out.expected_moves if reachable else None, policy=policy,
        path=path, path_ned=ned_path(world, path), time_steps=_steps(path),
        engine=engine, states=out.states, transitions=out.transitions,
        timings=timings, precision=precision, pmax=float(out.pmax), tie=float(out.tie),
        pmax_shortfall=shortfall, pmax_precision=out.pmax_precision,
        message="" if reachable else "the goal cannot be reached safely",
        extra={"choices": out.choices, "kept_choices": out.kept_choices, "rmin": out.rmin,
               **extra},
        **common,
    )  # fmt: skip


def plan_explicit(
    world: World,
    mission: Mission,
    *,
    start: Index3 | None,
    engine: Engine,
    workdir: Path,
    timeout: float,
) -> PolicyPlan:
    """The same policy on Storm's numpy-built model (`engines.storm.explicit_policy`).

    The PRISM text is still written to `workdir`: it is what a user opens.
    """
    t0 = time.perf_counter()
    model, kind, route = build_stochastic_model(world, mission, start=start)
    model_path, _ = model.write(workdir)
    s = _start(model)
    goal = world.goal_index
    generate = time.perf_counter() - t0
    common = _Common(encoding="explicit", kind=kind, start=s, goal=goal,
                     route=route, model_file=str(model_path),
                     features=mission.names)  # fmt: skip
    blocked = _blocked(world, s, goal, mission, route)
    if blocked:
        return _unreachable(blocked, "storm", generate, t0, **common)
    out = _solve_region(world, mission, model, engine, s, route, max(1e-3, timeout - generate))
    took = _timings(out.timings, generate, t0)
    return _policy_plan(
        world, out, "storm", out.policy, tuple(out.run), took, _region_precision(out), common,
        shortfall=float(out.pmax_shortfall), scope=out.scope,
    )  # fmt: skip


def _solve_region(
    world: World,
    mission: Mission,
    model: PrismModel,
    engine: Engine,
    s: Index3,
    route: tuple[Index3, ...],
    left: float,
) -> RegionPolicy:
    """The explicit route's policy: wind, or past the probabilistic drone on `route`."""
    from verifly.engines.storm.explicit_policy import solve_prob_drone, solve_wind
    from verifly.wavefront import FreeSpace

    space = FreeSpace.from_blocked(world.blocked)
    goal = world.goal_index
    if mission.wind is not None:
        w = mission.wind
        d = w.direction
        direction = (int(d[0]), int(d[1]), int(d[2])) if d is not None else None
        return engine.solve_explicit(
            model, "wind",
            lambda ex: solve_wind(space, s, goal, success=w.success, drift=w.drift,
                                  direction=direction, tie=ex.tie, promise=ex.pmax_precision,
                                  timeout=left),
            timeout=left,
        )  # fmt: skip
    drone = mission.probabilistic_drones[0]
    chain = drone_chain(route, (~world.blocked).tolist(), world.shape, drone.p_advance,
                        drone.p_hover, drone.p_drift)  # fmt: skip
    return engine.solve_explicit(
        model, "prob_drone",
        lambda ex: solve_prob_drone(space, s, goal, chain=chain,
                                    safety=drone.safety_distance, tie=ex.tie,
                                    promise=ex.pmax_precision, timeout=left),
        timeout=left,
    )  # fmt: skip


def _region_precision(out: RegionPolicy) -> str:
    """The solver's settings, the Pmax bracket of the region and the policy's shortfall."""
    whole = out.scope.startswith("every point")
    bound = (
        f"Pmax {out.pmax:.12g} on {out.scope}"
        if whole
        else f"Pmax <= {out.pmax:.12g}, an upper bound from {out.scope} (counted as "
        "reaching the goal)"
    )
    return (
        f"{out.precision}; {bound}; the policy's own probability {out.probability:.12g} "
        f"(its chain, sound), so it falls short of Pmax by at most {out.pmax_shortfall:.3g}"
        f" (promised: at most {out.pmax_precision or 0.0:.3g})"
    )
