"""Plans as policies, for worlds where moves are uncertain: wind, a randomly moving drone.

`plan_stochastic` builds the scenario's model (`verifly.model.stochastic`), has Storm
compute the lexicographic policy (`verifly.engines.storm_policy`) and returns a
`PolicyPlan`:

* `probability`: the probability that the drone, following `policy`, reaches the goal
  without crashing (into an obstacle after a drift, out of the grid, or within the
  safety distance of the other drone). It is the policy's own value on its induced
  Markov chain, computed by Storm's sound solver. It is at most `pmax` (the maximum
  over all policies) and, on Storm's routes, within `pmax_precision` (default 2e-6) of
  it: probabilities within `tie` (relative 1e-6, then absolute and smaller until that
  promise holds) of the best in a state count as equal, or the policy would circle
  waiting for a favourable drift to gain 1e-7 (see `verifly.engines.policy_ties`).
* `expected_moves`: among the policies that achieve that maximum (so understood), the
  fewest expected commands (moves, and waits for the other-drone model) until the run ends, a run
  ending at the goal, at a crash, or in a state from which the goal cannot be reached
  any more. With `probability` 1 this is the expected number of moves to the goal.
* `policy`: what to do in every state the policy can reach. Wind: grid point to the
  next grid point to command. Other drone (`progress` encoding): (grid point, their
  progress `k`) to the next point; `product` encoding: (grid point, k, their point).
  Waiting is the point itself. `next_move` reads it; the controller calls it after
  every move from wherever the drone actually is, so a drift the model foresaw needs
  no re-plan.
* `path`: the likeliest run without a crash (for wind: every move succeeding).

Supported: wind alone, or one probabilistic other drone alone. Wind together with a
probabilistic drone, a battery, cost areas or known-path drones is refused with an
`InputError` rather than planned with part of the scenario ignored.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from verifly.engines.base import Engine, PrismModel
from verifly.errors import EngineUnavailable, InputError
from verifly.model.stochastic import build_prob_drone_model, build_wind_model
from verifly.moves import ACTION_DELTAS as _DELTA
from verifly.world import Index3, Vec3, World

PolicyKey = Any  # Index3 | tuple[Index3, int] | tuple[Index3, int, Index3]


@dataclass(frozen=True)
class PolicyPlan:
    """A policy with the probability it guarantees (see the module doc for each field)."""

    reachable: bool
    probability: float
    expected_moves: float | None
    policy: Mapping[PolicyKey, Index3]
    path: tuple[Index3, ...]
    path_ned: tuple[Vec3, ...]
    engine: str
    states: int
    transitions: int
    timings: Mapping[str, float]
    model_file: str
    precision: str
    encoding: str
    kind: str = "wind"
    start: Index3 = (0, 0, 0)
    goal: Index3 = (0, 0, 0)
    pmax: float = 0.0
    route: tuple[Index3, ...] = ()
    message: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int | None:
        """Moves along `path` (the likeliest run), None when it does not reach the goal."""
        return len(self.path) - 1 if self.path and self.path[-1] == self.goal else None

    def next_move(
        self, position: Index3, progress: int | None = None, other: Index3 | None = None
    ) -> Index3 | None:
        return next_move(self.policy, position, progress, other)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; the keys of `Plan.to_dict()` plus probability, expected_moves, policy."""
        rows = []
        for key, nxt in self.policy.items():
            if isinstance(key[0], tuple):
                row: dict[str, Any] = {"at": list(key[0]), "progress": key[1]}
                if len(key) > 2:
                    row["other_at"] = list(key[2])
            else:
                row = {"at": list(key)}
            row["next"] = list(nxt)
            rows.append(row)
        em = self.expected_moves
        return {
            "reachable": self.reachable,
            "length": self.length,
            "path": [list(p) for p in self.path],
            "path_ned": [list(p) for p in self.path_ned],
            "engine": self.engine,
            "states": self.states,
            "transitions": self.transitions,
            "timings": dict(self.timings),
            "model_file": self.model_file,
            "precision": self.precision,
            "encoding": self.encoding,
            "kind": self.kind,
            "start": list(self.start),
            "goal": list(self.goal),
            "value": self.probability,
            "message": self.message,
            "probability": self.probability,
            "pmax": self.pmax,
            "expected_moves": em if em is not None and math.isfinite(em) else None,
            "expected_moves_means": (
                "expected commands (moves and waits) until the goal, a crash, or a state "
                "from which the goal is out of reach, over the policies of maximal probability"
            ),
            "policy": rows,
            "route": [list(p) for p in self.route],
            "objective": self.extra.get("objective", OBJECTIVE),
            "tie": self.extra.get("tie"),
            # How far the policy flown may fall below Pmax (pmax - probability, where
            # `pmax` is Storm's value or, on the explicit route, a certified upper bound).
            "pmax_shortfall": self.extra.get(
                "pmax_shortfall", max(0.0, self.pmax - self.probability)
            ),
            # What the policy promises: pmax_shortfall <= pmax_precision (policy_ties).
            "pmax_precision": self.extra.get("pmax_precision"),
        }


def next_move(
    policy: Mapping[PolicyKey, Index3],
    position: Index3,
    progress: int | None = None,
    other: Index3 | None = None,
) -> Index3 | None:
    """The grid point to command next from `position` (itself means hover one step).

    Give `progress` (the other drone's route index, see `progress_of`) for an
    other-drone policy, and also `other` (its point) for a product-encoding policy.
    None: nothing to do (at the goal), or a state the policy never reaches (re-plan).
    """
    p = tuple(int(c) for c in position)
    key: PolicyKey = p
    if progress is not None:
        key = (p, int(progress)) if other is None else (p, int(progress), tuple(other))
    return policy.get(key)


def progress_of(route: Sequence[Index3], observed: Index3, previous: int) -> int:
    """The other drone's progress from where it is seen, given its last known progress.

    In the model it only ever advances one point, or keeps its progress (hovering, or
    blown to a neighbour for one step); so it is `previous + 1` if seen there, else
    `previous`. Seen further along its route (an observation was missed), it is the
    first index after `previous` where it is seen.
    """
    obs = tuple(int(c) for c in observed)
    for k in range(previous + 1, len(route)):
        if tuple(route[k]) == obs:
            return k
    return previous


def _ned(world: World, p: Index3) -> Vec3:
    x, y, z = world.grid_to_ned(p)
    return (x + 0.0, y + 0.0, z + 0.0)


def _pos(v: Mapping[str, int]) -> Index3:
    return (int(v["x"]), int(v["y"]), int(v["z"]))


def build_stochastic_model(
    world: World, scenario: Any, *, start: Index3 | None = None, encoding: str | None = None
) -> tuple[PrismModel, str, tuple[Index3, ...]]:
    """The scenario's model, its kind ("wind" / "prob_drone") and the other drone's route."""
    probabilistic = [d for d in scenario.other_drones if d.mode == "probabilistic"]
    known = [d for d in scenario.other_drones if d.mode != "probabilistic"]
    unsupported = []
    if scenario.wind is not None and probabilistic:
        unsupported.append("wind together with a probabilistic drone")
    if len(probabilistic) > 1:
        unsupported.append("more than one probabilistic drone")
    if known and (probabilistic or scenario.wind is not None):
        unsupported.append("known-path drones")
    if getattr(scenario, "battery", None) is not None:
        unsupported.append("a battery")
    if getattr(scenario, "cost_areas", ()):
        unsupported.append("cost areas")
    if unsupported:
        raise InputError(
            f"{scenario.source}: wind / probabilistic-drone planning does not support "
            f"{', '.join(unsupported)} yet"
        )
    if scenario.wind is not None:
        w = scenario.wind
        model = build_wind_model(
            world,
            success=w.success,
            drift=w.drift,
            direction=tuple(w.direction) if w.direction is not None else None,
            start=start,
        )
        return model, "wind", ()
    if not probabilistic:
        raise InputError(f"{scenario.source}: no [wind] and no probabilistic other drone")
    d = probabilistic[0]
    route = tuple(tuple(int(c) for c in p) for p in d.grid_path)
    model = build_prob_drone_model(
        world,
        route=route,  # type: ignore[arg-type]
        p_advance=d.p_advance,
        p_hover=d.p_hover,
        p_drift=d.p_drift,
        safety_distance=d.safety_distance,
        start=start,
        encoding=encoding or "progress",
    )
    return model, "prob_drone", route  # type: ignore[return-value]


def plan_stochastic(
    world: World,
    scenario: Any,
    *,
    start: Index3 | None = None,
    engine: Engine,
    workdir: Path,
    timeout: float = 120.0,
    battery_level: int | None = None,
    encoding: str | None = None,
) -> PolicyPlan:
    """The policy of maximal probability to reach the goal safely, then fewest moves.

    `encoding` chooses the other-drone encoding (`progress`, default, or `product`).
    `battery_level` must be None: battery is not combined with these models.
    """
    t0 = time.perf_counter()
    if battery_level is not None:
        raise InputError("a battery level cannot be combined with wind / probabilistic drones")
    if encoding != "explicit" and not engine.capabilities.policies:
        raise EngineUnavailable(
            f"policies need Storm (engine {engine.name!r} has no policy export); the written "
            "model still checks in PRISM: prism MODEL.pm -pf 'Pmax=? [ F \"goal\" ]'"
        )
    explicit = encoding == "explicit"
    model, kind, route = build_stochastic_model(
        world, scenario, start=start, encoding=None if explicit else encoding
    )
    if explicit:
        return _plan_explicit(world, scenario, model, kind, route, engine, Path(workdir),
                              timeout, t0)  # fmt: skip
    s = _start_of(model)
    goal = world.goal_index
    enc = str(model.meta["encoding"])
    generate = time.perf_counter() - t0
    model_file = str(Path(workdir) / f"{model.name}.pm")
    common: dict[str, Any] = dict(
        encoding=enc, kind=kind, start=s, goal=goal, route=route, model_file=model_file
    )
    blocked = [what for what, p in (("start", s), ("goal", goal)) if not world.is_free(p)]
    if blocked:
        model.write(Path(workdir))
        return PolicyPlan(
            reachable=False, probability=0.0, expected_moves=None, policy={}, path=(),
            path_ned=(), engine=engine.name, states=0, transitions=0,
            timings={"generate": generate, "total": time.perf_counter() - t0}, precision="",
            message=f"{' and '.join(blocked)} inside an obstacle: nothing to check", **common,
        )  # fmt: skip
    out = engine.solve_policy(model, workdir=Path(workdir), timeout=max(1e-3, timeout - generate))
    policy: dict[PolicyKey, Index3] = {}
    for valuation, action in out["policy"]:
        p = _pos(valuation)
        d = _DELTA.get(action)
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
    path: list[Index3] = []
    for valuation in out["run"]:
        if valuation.get("c", 0) == 0:
            path.append(_pos(valuation))
    # Hovering shows as a repeated point: kept, it is one step of the schedule.
    probability = float(out["probability"])
    reachable = probability > 0.0
    timings = {k: float(v) for k, v in out["timings"].items()}
    timings["generate"] = generate
    timings["total"] = time.perf_counter() - t0
    em = out["expected_moves"] if reachable else None
    return PolicyPlan(
        reachable=reachable,
        probability=probability,
        expected_moves=em,
        policy=policy,
        path=tuple(path) if out["run_reaches_goal"] else (),
        path_ned=tuple(_ned(world, p) for p in path) if out["run_reaches_goal"] else (),
        engine=engine.name,
        states=out["states"],
        transitions=out["transitions"],
        timings=timings,
        precision=out["precision"],
        pmax=float(out["pmax"]),
        message="" if reachable else "the goal cannot be reached safely",
        extra={
            "choices": out["choices"],
            "kept_choices": out["kept_choices"],
            "tie": out.get("tie", 0.0),
            "rmin": out.get("rmin"),
            "objective": out.get("objective", OBJECTIVE),
            "pmax_precision": out.get("pmax_precision"),
        },
        **common,
    )


OBJECTIVE = (
    "max probability of reaching the goal safely, choices within tie (relative) of the "
    "best one-step probability counting as equal; then fewest expected moves"
)


def _start_of(model: PrismModel) -> Index3:
    """The start grid point the model was built from (its metadata)."""
    x, y, z = (int(c) for c in cast("Sequence[int]", model.meta["start"]))
    return (x, y, z)


def _plan_explicit(
    world: World,
    scenario: Any,
    model: PrismModel,
    kind: str,
    route: tuple[Index3, ...],
    engine: Engine,
    workdir: Path,
    timeout: float,
    t0: float,
) -> PolicyPlan:
    """`plan_stochastic` on the numpy-built model (`storm_explicit_policy`).

    The PRISM text (`model`) is still written to `workdir`: it is what a user opens.
    """
    from verifly.engines.storm_explicit_policy import solve_prob_drone, solve_wind
    from verifly.model.stochastic import drone_chain
    from verifly.wavefront import FreeSpace

    model_path, _ = model.write(workdir)
    s = _start_of(model)
    goal = world.goal_index
    generate = time.perf_counter() - t0
    common: dict[str, Any] = dict(encoding="explicit", kind=kind, start=s, goal=goal,
                                  route=route, model_file=str(model_path))  # fmt: skip
    blocked = [what for what, p in (("start", s), ("goal", goal)) if not world.is_free(p)]
    drone = next((d for d in scenario.other_drones if d.mode == "probabilistic"), None)
    if drone is not None and route:
        near = max(abs(a - b) for a, b in zip(s, route[0], strict=True))
        if near <= drone.safety_distance:
            blocked.append("start (within the other drone's safety distance)")
    if blocked:
        return PolicyPlan(
            reachable=False, probability=0.0, expected_moves=None, policy={}, path=(),
            path_ned=(), engine="storm", states=0, transitions=0,
            timings={"generate": generate, "total": time.perf_counter() - t0}, precision="",
            message=f"{' and '.join(blocked)} inside an obstacle: nothing to check", **common,
        )  # fmt: skip
    space = FreeSpace.from_blocked(world.blocked)
    left = max(1e-3, timeout - generate)
    if kind == "wind":
        w = scenario.wind
        out = engine.solve_explicit(model, "wind", lambda ex: solve_wind(
            space, s, goal, success=w.success,  # type: ignore[arg-type]
            drift=w.drift, direction=tuple(w.direction) if w.direction is not None else None,
            tie=ex.tie, promise=ex.pmax_precision, timeout=left,
        ), timeout=left)  # fmt: skip
    else:
        assert drone is not None
        chain = drone_chain(route, (~world.blocked).tolist(), world.shape, drone.p_advance,
                            drone.p_hover, drone.p_drift)  # fmt: skip
        out = engine.solve_explicit(model, "prob_drone", lambda ex: solve_prob_drone(
            space, s, goal, chain=chain, safety=drone.safety_distance,  # type: ignore[arg-type]
            tie=ex.tie, promise=ex.pmax_precision, timeout=left), timeout=left)  # fmt: skip
    probability = float(out["probability"])
    reachable = probability > 0.0
    timings = {k: float(v) for k, v in out["timings"].items()}
    timings["generate"] = generate + timings.pop("bfs", 0.0)
    timings["total"] = time.perf_counter() - t0
    shortfall = float(out.get("pmax_shortfall", 0.0))
    whole = str(out["scope"]).startswith("every point")
    bound = (
        f"Pmax {out['pmax']:.12g} on {out['scope']}"
        if whole
        else f"Pmax <= {out['pmax']:.12g}, an upper bound from {out['scope']} (counted as "
        "reaching the goal)"
    )
    precision = (
        f"{out['precision']}; {bound}; the policy's own probability {probability:.12g} "
        f"(its chain, sound), so it falls short of Pmax by at most {shortfall:.3g}"
        f" (promised: at most {float(out.get('pmax_precision') or 0.0):.3g})"
    )
    path = tuple(out["run"]) if out["run_reaches_goal"] else ()
    return PolicyPlan(
        reachable=reachable,
        probability=probability,
        expected_moves=out["expected_moves"] if reachable else None,
        policy=out["policy"],
        path=path,
        path_ned=tuple(_ned(world, p) for p in path),
        engine="storm",
        states=out["states"],
        transitions=out["transitions"],
        timings=timings,
        precision=precision,
        pmax=float(out["pmax"]),
        message="" if reachable else "the goal cannot be reached safely",
        extra={
            "choices": out["choices"],
            "kept_choices": out["kept_choices"],
            "tie": out["tie"],
            "rmin": out["rmin"],
            "objective": out.get("objective", OBJECTIVE),
            "pmax_shortfall": shortfall,
            "pmax_precision": out.get("pmax_precision"),
            "scope": out["scope"],
        },
        **common,
    )
