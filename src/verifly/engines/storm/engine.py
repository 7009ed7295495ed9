"""Storm, through stormpy 2.x, as verifly's engines: `StormEngine` on PRISM text (it
also declares, and hands on, policies and numpy-built models) and `StormPolicyEngine`.

The solving is in `text` (text models: time-outs and soundness are described
there), `policy` (lexicographic policies) and `explicit` (numpy-built
models); this module holds only the engine classes, so those modules never import it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from verifly.engines.base import (
    Capabilities,
    EngineResult,
    ExplicitRoute,
    PolicyData,
    PrismModel,
    R,
)
from verifly.engines.base import Engine as Engine
from verifly.engines.storm.policy import POLICY_PRECISION, TIE_TOLERANCE, solve_policy_text
from verifly.engines.storm.text import (
    DEFAULT_PRECISION,
    GOAL_LABEL,
    solve_file,
    solve_text,
    storm_available,
    storm_capabilities,
    valuations,
)
from verifly.engines.storm.ties import PMAX_PRECISION
from verifly.errors import EngineUnavailable

if TYPE_CHECKING:
    from verifly.engines.storm.explicit import ExplicitStormEngine

# Re-exported: what callers have imported from here.
__all__ = [
    "DEFAULT_PRECISION",
    "GOAL_LABEL",
    "StormEngine",
    "StormPolicyEngine",
    "solve_file",
    "storm_capabilities",
    "valuations",
]


class StormEngine(Engine):
    """Storm via stormpy: sparse engine, sound value iteration, scheduler followed.

    Policies go to `StormPolicyEngine` (at its finer precision), numpy-built models to
    `ExplicitStormEngine`: one Storm engine declares and solves all of them.
    """

    name = "storm"
    tie: float | None = None  # `StormPolicyEngine`'s tie tolerance, also for explicit policies
    pmax_precision: float | None = None  # its promise (pmax - probability), likewise

    def __init__(self, *, isolate: bool = True, precision: float = DEFAULT_PRECISION) -> None:
        self.isolate = isolate
        self.precision = precision

    @property
    def capabilities(self) -> Capabilities:
        return storm_capabilities(isolate=self.isolate)

    def solve_policy(self, model: PrismModel, *, workdir: Path, timeout: float) -> PolicyData:
        """The lexicographic policy by `StormPolicyEngine` (precision at most 1e-10)."""
        policy = StormPolicyEngine(
            isolate=self.isolate,
            precision=min(self.precision, POLICY_PRECISION),
            tie=TIE_TOLERANCE,
        )
        return policy.solve_policy(model, workdir=workdir, timeout=timeout)

    def solve_explicit(
        self,
        model: PrismModel,
        route: ExplicitRoute,
        work: Callable[[ExplicitStormEngine], R],
        *,
        timeout: float,
    ) -> R:
        """`work` on a default `ExplicitStormEngine` (numpy-built models, in this process)."""
        from verifly.engines.storm.explicit import ExplicitStormEngine
        from verifly.engines.storm.policy import TIE_TOLERANCE
        from verifly.engines.storm.ties import PMAX_PRECISION

        tie = TIE_TOLERANCE if self.tie is None else self.tie
        pmax = PMAX_PRECISION if self.pmax_precision is None else self.pmax_precision
        return work(ExplicitStormEngine(tie=tie, pmax_precision=pmax))

    def available(self) -> tuple[bool, str]:
        return storm_available()

    def solve(self, model: PrismModel, *, workdir: Path, timeout: float) -> EngineResult:
        """Write the model, check its objective with Storm and follow the optimal scheduler."""
        ok, why = self.available()
        if not ok:
            raise EngineUnavailable(why)
        return solve_text(
            model, workdir=workdir, timeout=timeout, precision=self.precision,
            isolate=self.isolate,
        )  # fmt: skip


class StormPolicyEngine(StormEngine):
    """`StormEngine` that can also return the whole lexicographic policy.

    Default precision 1e-10: the policy's probability can fall below Pmax by about the
    tolerance times the expected moves, so a finer precision keeps it within 1e-6.
    `tie`: one-step probabilities this close (relative) count as equal (module doc), or
    closer (absolute) until the policy is within `pmax_precision` of Pmax (`ties`).
    """

    tie: float  # set in __init__: never the base's None ("the defaults")
    pmax_precision: float

    def __init__(
        self,
        *,
        isolate: bool = True,
        precision: float = POLICY_PRECISION,
        tie: float = TIE_TOLERANCE,
        pmax_precision: float = PMAX_PRECISION,
    ) -> None:
        super().__init__(isolate=isolate, precision=precision)
        self.tie = float(tie)
        self.pmax_precision = float(pmax_precision)

    def solve_policy(self, model: PrismModel, *, workdir: Path, timeout: float) -> PolicyData:
        """Write the model and compute its policy (see the module doc); plain data out."""
        ok, why = self.available()
        if not ok:
            raise EngineUnavailable(why)
        return solve_policy_text(
            model, workdir=workdir, timeout=timeout, precision=self.precision, tie=self.tie,
            promise=self.pmax_precision, isolate=self.isolate,
        )  # fmt: skip
