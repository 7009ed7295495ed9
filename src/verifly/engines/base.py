"""The contract every model-checking engine meets.

An engine takes a `PrismModel` (PRISM-language text plus the properties to check and
how to read a drone position out of a state) and returns an `EngineResult`: the value of
the objective at the initial state and, where a strategy exists, the run it induces from
the initial state, as a list of variable valuations. What the run *means* for the drone
(path, policy, battery left) is the planner's business, not the engine's.

Engines own their time-outs and their error messages: any failure is an `EngineError`
carrying the engine's own words, never a Python traceback.

Every engine declares what it solves (`Engine.capabilities`, a frozen `Capabilities`):
the objectives, deterministic and/or stochastic models, whether it returns policies,
whether it reads PRISM text and which numpy-built ("explicit") routes it runs, and
whether it solves in this process or in a child. Planners and the resolver read the
declaration and never probe an engine's class or methods, so a wrapper that passes the
declaration through (`verifly.testing.faulty`) takes the very route the engine it wraps
would take. What a mission asks of an engine is a `Needs`; `Capabilities.why_not(needs)`
says in one line why an engine does not fit, `Capabilities.route(needs)` which route
(explicit or text) it takes.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, Literal, TypeVar

from verifly.errors import EngineUnavailable
from verifly.model.prism_model import PrismModel

R = TypeVar("R")
P = TypeVar("P")
S = TypeVar("S")

Objective = Literal[
    "min_moves", "min_time_steps", "reach_probability", "max_prob_then_min_expected"
]
"""What is optimised: fewest moves (a path), fewest time steps (moves plus waits: battery,
cost areas, known drones), the probability that a given path is flown safely (checks),
maximal probability of the goal then fewest expected moves (a policy)."""
ModelKind = Literal["deterministic", "stochastic"]
ExplicitRoute = Literal["grid", "costs", "known_drones", "wind", "prob_drone"]
"""The numpy-built models (`verifly.model.explicit`): the plain grid, entry costs for
battery and cost areas, the time-expanded grid past known drones, wind and one
probabilistic drone."""
ExplicitSolver = Any
"""What `Engine.solve_explicit` hands its `work`: the engine's own solver of numpy-built
models. Its type is the engine's, so the contract, which names no engine, leaves it open;
the route functions that take it live beside it in the engine's package."""
Process = Literal["in_process", "child"]


Route = Literal["explicit", "text"]
ENCODINGS_WITH_EXPLICIT = ("auto", "explicit")


@dataclass(frozen=True)
class Needs:
    """What a mission asks of an engine.

    `explicit_route` is the numpy-built route that exists for the mission's features
    (None: only the PRISM text route exists); `encoding` is what the user asked for:
    `auto` takes the explicit route where the engine has it, `explicit` insists on it,
    `lean` / `seed` / `progress` / `product` insist on the text.
    """

    objective: Objective
    model: ModelKind = "deterministic"
    policy: bool = False
    explicit_route: ExplicitRoute | None = None
    encoding: str = "auto"

    def describe(self) -> str:
        what = self.objective.replace("_", " ")
        return what + (f" (explicit route {self.explicit_route})" if self.explicit_route else "")


@dataclass(frozen=True)
class Capabilities:
    """What an engine solves; see the module docstring."""

    objectives: frozenset[Objective] = frozenset(
        {"min_moves", "min_time_steps", "reach_probability"}
    )
    models: frozenset[ModelKind] = frozenset({"deterministic"})
    policies: bool = False
    prism_text: bool = True
    explicit_routes: frozenset[ExplicitRoute] = frozenset()
    process: Process = "in_process"

    def route(self, needs: Needs) -> Route | None:
        """The route this engine takes for `needs`, or None when it has neither."""
        wants_explicit = needs.encoding in ENCODINGS_WITH_EXPLICIT
        if wants_explicit and needs.explicit_route in self.explicit_routes:
            return "explicit"
        if self.prism_text and needs.encoding != "explicit":
            return "text"
        return None

    def why_not(self, needs: Needs, name: str = "the engine") -> str | None:
        """One line saying why this engine cannot solve `needs`, or None when it can."""
        if needs.objective not in self.objectives:
            return f"{name} does not solve {needs.objective.replace('_', ' ')}"
        if needs.model not in self.models:
            return f"{name} solves no {needs.model} models"
        if needs.policy and not self.policies:
            return f"{name} returns no policies"
        if self.route(needs) is None:
            if needs.encoding == "explicit":
                route = needs.explicit_route
                return (
                    f"{name} has no explicit route for this mission ({route})"
                    if route is not None and self.explicit_routes
                    else f"{name} takes no numpy-built models (the explicit encoding)"
                    if route is not None
                    else "no explicit route exists for this mission: use the lean encoding"
                )
            return f"{name} takes no PRISM text"
        return None


@dataclass
class EngineResult:
    """What an engine found for the objective at the initial state."""

    engine: str
    value: float
    run: list[dict[str, int]]
    states: int
    transitions: int
    timings: dict[str, float]
    precision: str = ""
    choices: int | None = None
    message: str = ""

    @property
    def finite(self) -> bool:
        return math.isfinite(self.value)


Valuation = dict[str, int]
"""A state of a PRISM-text model: its variables' values."""


@dataclass(frozen=True)
class PolicyResult(Generic[P, S]):
    """The lexicographic policy an engine found, its own values and the model's size.

    `P` is how the policy is given, `S` a state of its likeliest run: on the PRISM text
    route (`Engine.solve_policy`, a `TextPolicy`) the (valuation, action) pairs of the
    states the policy reaches and valuations; on the numpy-built routes the next point
    for every reachable point (or (point, progress)) and points.
    """

    pmax: float  # Pmax at the initial state (on a region: an upper bound on it)
    probability: float  # the policy's own probability of the goal (sound, induced chain)
    expected_moves: float  # the policy's expected moves to goal, crash or stuck
    rmin: float | None  # Rmin on the sub-MDP the policy was chosen from (None: not given)
    policy: P
    run: list[S]  # the likeliest run under the policy
    run_reaches_goal: bool
    states: int
    transitions: int
    choices: int
    kept_choices: int  # choices left in the sub-MDP of maximal probability
    timings: dict[str, float]
    precision: str  # the solver settings, in words
    tie: float  # the tie tolerance of the pass that kept the promise
    tie_kind: str = ""  # "relative" or "absolute" ("": the engine does not say)
    pmax_precision: float | None = None  # the promise: pmax - probability at most this
    objective: str = ""
    pmax_shortfall: float = 0.0  # numpy-built routes: pmax - probability, at least 0
    scope: str = ""  # numpy-built routes: the region the model covers, in words


TextPolicy = PolicyResult[list[tuple[Valuation, str]], Valuation]
"""What `Engine.solve_policy` returns: the policy as (state valuation, action) pairs."""


class Engine(ABC):
    """A model checker verifly can drive."""

    name: str = "engine"

    @property
    def capabilities(self) -> Capabilities:
        """What the engine solves; an engine overrides it (a class attribute or a property)."""
        return Capabilities()

    @abstractmethod
    def solve(self, model: PrismModel, *, workdir: Path, timeout: float) -> EngineResult:
        """Check `model.objective` from the initial state and follow its optimal strategy.

        Writes the model and properties into `workdir`. Raises `EngineError` (or
        `EngineTimeout`) with the engine's own message on failure.
        """

    def available(self) -> tuple[bool, str]:
        """Whether the engine runs here, and why not if it does not."""
        return True, ""

    def solve_policy(self, model: PrismModel, *, workdir: Path, timeout: float) -> TextPolicy:
        """The whole policy of max probability, then fewest expected moves (engines with
        `capabilities.policies`)."""
        raise EngineUnavailable(
            f"policies need Storm or PRISM (engine {self.name!r} returns none); the written "
            "model still checks in PRISM: prism MODEL.pm -pf 'Pmax=? [ F \"goal\" ]'"
        )

    def solve_explicit(
        self,
        model: PrismModel,
        route: ExplicitRoute,
        work: Callable[[ExplicitSolver], R],
        *,
        timeout: float,
    ) -> R:
        """Solve `model` on its numpy-built twin: `work(solver)`, the engine's `ExplicitSolver`
        (engines with `route` in `capabilities.explicit_routes`).

        `model` is the PRISM text of the same model, already written for the user; it
        names the call (fault injection keys on `model.name`). `work` runs the route's
        solver (e.g. `lambda ex: ex.solve_world(world, start, timeout=t)`).
        """
        return work(self.explicit_solver(route))

    def explicit_solver(self, route: ExplicitRoute) -> ExplicitSolver:
        """The engine's solver of numpy-built models (engines with `route` in
        `capabilities.explicit_routes` override it)."""
        raise EngineUnavailable(
            f"the explicit encoding needs the Storm engine, not {self.name} "
            f"(no explicit route {route!r}); use the lean encoding"
        )
