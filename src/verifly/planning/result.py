"""The one result of planning: `Plan`, and the kinds that add their own fields.

Every caller reads a `Plan` the same way: `reachable`, `value` and the `objective` it is
the value of, `path` (grid points) and `path_ned` (AirSim positions), the certificate in
`precision`, `timings`, `model_file`, `states` / `transitions`, `engine`, `encoding`,
`kind`, `start` / `goal`, `message`. The quantities below are defined once, for every
kind (the JSON keys of `to_dict` are the same names; `verifly/data/plan.schema.json`):

* `moves` (`length`): unit moves along `path`, None without a path to the goal.
* `time_steps`: time steps along `path`, each move or wait one step (moves + waits).
* `expected_moves`: the expected number of commands until the run ends, a command being
  a move or a one-step wait; so it is the expected number of time steps. For a
  deterministic plan it is `time_steps`.
* `probability`: of reaching the goal safely; 1.0 or 0.0 unless the plan is a policy.

Kinds: a plain `Plan` (kind `basic` / `new_path`, fewest moves); `SchedulePlan` (kind
`mission`: waits, times, battery); `PolicyPlan` (kind `wind` / `prob_drone`: the policy,
`pmax`, the other drone's `route`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from verifly.world import Index3, Vec3

# The objectives, as `Plan.objective` names them.
MIN_MOVES = "min moves"
MIN_TIME_STEPS = "min time steps"
MIN_TIME_STEPS_BATTERY = "min time steps s.t. battery"
MAX_PROBABILITY = "max probability (choices within tie of the best), then min expected time steps"

# A policy's state: our grid point; with another drone also its progress, and in the
# product encoding its grid point.
PolicyKey = Index3 | tuple[Index3, int] | tuple[Index3, int, Index3]


def _finite(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) else None


def _moves(path: Sequence[Index3]) -> int:
    return sum(1 for a, b in zip(path, path[1:], strict=False) if a != b)


@dataclass(frozen=True)
class Plan:
    """A planned path and the certificate behind it (the fields every kind has)."""

    reachable: bool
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
    objective: str = MIN_MOVES
    message: str = ""
    probability: float = 0.0
    expected_moves: float | None = None
    time_steps: int | None = None
    # What the run that made it adds (`verifly.plan`, `verifly plan`): `scenario`, `out`,
    # `engine_reason`, `world`. Empty for a plan made by `planning.plan` itself.
    run: Mapping[str, object] = field(default_factory=dict, repr=False, compare=False, kw_only=True)

    @property
    def length(self) -> int | None:
        """Unit moves along `path` (repeated points are waits), None without a path to
        the goal."""
        if not self.reachable or not self.path or self.path[-1] != self.goal:
            return None
        return _moves(self.path)

    @property
    def moves(self) -> int | None:
        return self.length

    # A plain plan is a schedule without waits, from step 0 (`SchedulePlan` has its own).
    @property
    def waits(self) -> tuple[int, ...]:
        return (0,) * len(self.path)

    @property
    def times(self) -> tuple[int, ...]:
        return tuple(range(len(self.path)))

    def timeline(self) -> tuple[Index3, ...]:
        """The drone's grid point at every time step from the start to arrival."""
        return self.path

    def kind_fields(self) -> dict[str, object]:
        """The JSON of the fields a kind adds; a plain plan is a schedule without waits."""
        return {
            "waits": list(self.waits),
            "times": list(self.times),
            "start_step": 0,
            "battery_capacity": None,
            "battery_start": None,
            "battery_left": None,
            "battery_limited": False,
            "features": [],
            "pmax": None,
            "policy": None,
            "route": [],
            "tie": None,
            "pmax_shortfall": None,
            "pmax_precision": None,
            "extra": {},
        }

    def to_dict(self, *, policy: bool = True, run: bool = False) -> dict[str, object]:
        """JSON-ready, the same keys for every kind (see the module doc and the schema).

        `policy=False` leaves a policy's rows out (`policy` null), as the run summary does;
        `run=True` adds the keys of `run`, as `verifly plan --json` prints them.
        """
        d: dict[str, object] = {
            "reachable": self.reachable,
            "kind": self.kind,
            "objective": self.objective,
            "value": _finite(self.value),
            "moves": self.moves,
            "length": self.length,
            "time_steps": self.time_steps,
            "expected_moves": _finite(self.expected_moves),
            "probability": self.probability,
            "path": [list(p) for p in self.path],
            "path_ned": [list(p) for p in self.path_ned],
            "start": list(self.start),
            "goal": list(self.goal),
            "engine": self.engine,
            "encoding": self.encoding,
            "states": self.states,
            "transitions": self.transitions,
            "timings": {k: float(v) for k, v in self.timings.items()},
            "model_file": self.model_file,
            "precision": self.precision,
            "message": self.message,
        }
        d.update(self.kind_fields())
        if not policy:
            d["policy"] = None
        if run:
            d.update(self.run)
        return d

    def to_json(self, *, indent: int | None = None) -> str:
        """The JSON `verifly plan --json` prints (`indent=2`: the run folder's plan.json)."""
        return json.dumps(self.to_dict(run=True), indent=indent)


@dataclass(frozen=True)
class SchedulePlan(Plan):
    """A plan with its schedule: wait steps after, and time step at, each path point.

    `times[i]` is the step at which the drone arrives at `path[i]` (`times[0]` is the
    start step); it then hovers `waits[i]` steps before the next move, so
    `times[i+1] = times[i] + waits[i] + 1`.
    """

    kind: str = "mission"
    objective: str = MIN_TIME_STEPS
    waits: tuple[int, ...] = ()
    times: tuple[int, ...] = ()
    start_step: int = 0
    battery_capacity: int | None = None
    battery_start: int | None = None
    battery_left: int | None = None
    battery_limited: bool = False
    features: tuple[str, ...] = ()

    def timeline(self) -> tuple[Index3, ...]:
        """The drone's grid point at every time step from the start step to arrival."""
        out: list[Index3] = []
        for p, w in zip(self.path, self.waits, strict=True):
            out.extend([p] * (w + 1))
        return tuple(out)

    def kind_fields(self) -> dict[str, object]:
        d = super().kind_fields()
        d.update(
            waits=list(self.waits),
            times=list(self.times),
            start_step=self.start_step,
            battery_capacity=self.battery_capacity,
            battery_start=self.battery_start,
            battery_left=self.battery_left,
            battery_limited=self.battery_limited,
            features=list(self.features),
        )
        return d


@dataclass(frozen=True)
class PolicyPlan(Plan):
    """A policy with the probability it guarantees (`planning.policy` says how).

    `probability` is the policy's own value on its induced chain, at most `pmax` (the
    maximum over all policies). `policy` maps a state (grid point; with another drone
    also its progress `k`, and for the product encoding its point) to the next grid
    point to command; the point itself means hover one step. `path` is the likeliest
    run without a crash (hovering kept as a repeated point); `route` the other drone's.
    """

    kind: str = "wind"
    objective: str = MAX_PROBABILITY
    policy: Mapping[PolicyKey, Index3] = field(default_factory=dict)
    pmax: float = 0.0
    route: tuple[Index3, ...] = ()
    tie: float | None = None
    pmax_shortfall: float | None = None
    pmax_precision: float | None = None  # the promise: pmax_shortfall <= pmax_precision
    features: tuple[str, ...] = ()
    extra: Mapping[str, object] = field(default_factory=dict)

    def next_move(
        self, position: Index3, progress: int | None = None, other: Index3 | None = None
    ) -> Index3 | None:
        return next_move(self.policy, position, progress, other)

    def kind_fields(self) -> dict[str, object]:
        d = super().kind_fields()
        rows = []
        for key, nxt in self.policy.items():
            if isinstance(key[0], tuple):
                row: dict[str, object] = {"at": list(key[0]), "progress": int(key[1])}
                if len(key) > 2:
                    row["other_at"] = [int(c) for c in key[2]]
            else:
                row = {"at": list(key)}
            row["next"] = list(nxt)
            rows.append(row)
        shortfall = self.pmax_shortfall
        d.update(
            waits=None,
            times=None,
            features=list(self.features),
            pmax=self.pmax,
            policy=rows,
            route=[list(p) for p in self.route],
            tie=self.tie,
            pmax_shortfall=max(0.0, self.pmax - self.probability)
            if shortfall is None
            else shortfall,
            pmax_precision=self.pmax_precision,
            extra={k: v for k, v in self.extra.items() if v is not None},
        )
        return d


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
    p: Index3 = (int(position[0]), int(position[1]), int(position[2]))
    key: PolicyKey = p
    if progress is not None and other is None:
        key = (p, int(progress))
    elif progress is not None and other is not None:
        key = (p, int(progress), (int(other[0]), int(other[1]), int(other[2])))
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


@dataclass(frozen=True)
class CheckResult:
    """Whether a path can still be flown from its first point to its last.

    `reached` is the index of the last path point the check model gets to; when the
    path is blocked, `blocked_at` is the first point it cannot enter (0 when the first
    point itself is blocked).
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
