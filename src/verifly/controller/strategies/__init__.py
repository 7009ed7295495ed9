"""Flight strategies: how a plan is flown, one module each, picked once per mission.

    path.py     a plain path: straight segments, as fast as allowed
    timed.py    a mission plan: its path on the step clock, waits hovered, battery spent
    policy.py   a policy (wind, probabilistic drones): one decision per step from where
                the drone is
    composed.py a composed policy (features mixed): one decision per step from the
                whole state observed (point, battery, clocks, other drones, waits)
    base.py     `FlightStrategy`, what the checker, pilot, failsafe and report ask of one

`strategy_for(plan)` is the one place that knows the plan types; everything else in the
controller asks the strategy.
"""

from __future__ import annotations

from verifly.controller.strategies.base import FlightStrategy
from verifly.controller.strategies.composed import ComposedStrategy
from verifly.controller.strategies.path import PathStrategy
from verifly.controller.strategies.policy import PolicyStrategy
from verifly.controller.strategies.timed import TimedStrategy
from verifly.planning import PolicyPlan, SchedulePlan


def strategy_for(plan: object) -> FlightStrategy:
    """The strategy that flies `plan`: a policy, a timed schedule, or a plain path."""
    if isinstance(plan, PolicyPlan):
        if plan.kind == "composed":
            return ComposedStrategy()  # a policy over the whole composed state
        return PolicyStrategy()
    if isinstance(plan, SchedulePlan):
        return TimedStrategy()
    return PathStrategy()


__all__ = [
    "ComposedStrategy",
    "FlightStrategy",
    "PathStrategy",
    "PolicyStrategy",
    "TimedStrategy",
    "strategy_for",
]
