"""Flight strategies: how a plan is flown, one module each, picked once per mission.

    path.py     a plain path: straight segments, as fast as allowed
    timed.py    a mission plan: its path on the step clock, waits hovered, battery spent
    policy.py   a policy (wind, probabilistic drones): one decision per step from where
                the drone is
    base.py     `FlightStrategy`, what the checker, pilot, failsafe and report ask of one

`strategy_for(plan)` is the one place that knows the plan types; everything else in the
controller asks the strategy.
"""

from __future__ import annotations

from typing import Any

from verifly.controller.strategies.base import FlightStrategy
from verifly.controller.strategies.path import PathStrategy
from verifly.controller.strategies.policy import PolicyStrategy
from verifly.controller.strategies.timed import TimedStrategy
from verifly.errors import InputError
from verifly.planning import PolicyPlan, SchedulePlan


def strategy_for(plan: Any) -> FlightStrategy:
    """The strategy that flies `plan`: a policy, a timed schedule, or a plain path."""
    if isinstance(plan, PolicyPlan):
        if plan.kind == "composed":
            # Its policy is over the whole composed state (charge, clocks, every other
            # drone): no strategy follows that yet, so refuse before take-off.
            raise InputError(
                f"flying a mission that combines {', '.join(plan.features)} is not built "
                "yet; `verifly plan` shows its policy and guarantee"
            )
        return PolicyStrategy()
    if isinstance(plan, SchedulePlan):
        return TimedStrategy()
    return PathStrategy()


__all__ = ["FlightStrategy", "PathStrategy", "PolicyStrategy", "TimedStrategy", "strategy_for"]
