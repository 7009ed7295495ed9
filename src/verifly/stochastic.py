"""Deprecated: the old policy door, kept only until the issue-12 branches are merged.

Other branches of this session still import these names; each is the new code
underneath (`verifly.planning`, the model text in `verifly.model.missions`). New code
calls `planning.plan` with a `planning.Mission`; delete this module once nothing
imports it.
"""

from __future__ import annotations

from pathlib import Path

from verifly.engines.base import Engine
from verifly.planning import Mission, Plan, PolicyPlan, next_move, plan, progress_of
from verifly.scenario import Scenario
from verifly.world import Index3, World

__all__ = ["PolicyPlan", "next_move", "plan_stochastic", "progress_of"]


def plan_stochastic(
    world: World,
    scenario: Scenario,
    *,
    start: Index3 | None = None,
    engine: Engine,
    workdir: Path,
    timeout: float = 120.0,
    battery_level: int | None = None,
    encoding: str | None = None,
) -> Plan:
    """`planning.plan` of the scenario's mission (`encoding` None: the text route)."""
    return plan(world, Mission.from_scenario(scenario), engine, start=start,
                battery_level=battery_level, encoding=encoding or "progress",
                workdir=workdir, timeout=timeout)  # fmt: skip
