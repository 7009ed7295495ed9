"""Deprecated: the old mission door, kept only until the issue-12 branches are merged.

Other branches of this session still import these names; each is the new code
underneath (`verifly.planning`, the model text in `verifly.model.missions`). New code
calls `planning.plan` / `planning.check` with a `planning.Mission`; delete this module
once nothing imports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from verifly.engines.base import Engine
from verifly.model.missions import (
    TIME_OBJECTIVE,
    build_mission_check_model,
    build_mission_model,
    cost_areas_of,
    flight_actions,
    known_drones_of,
    mission_parts,
)
from verifly.planning import CheckResult, Plan, check, plan
from verifly.planning import Mission as MissionFeatures
from verifly.planning import SchedulePlan as MissionPlan
from verifly.world import Index3, World

__all__ = [
    "TIME_OBJECTIVE",
    "MissionFeatures",
    "MissionPlan",
    "build_mission_check_model",
    "build_mission_model",
    "check_mission",
    "cost_areas_of",
    "flight_actions",
    "known_drones_of",
    "mission_parts",
    "plan_mission",
]


def plan_mission(
    world: World,
    features: MissionFeatures,
    *,
    start: Index3 | None = None,
    battery_level: int | None = None,
    start_step: int = 0,
    engine: Engine,
    workdir: Path,
    timeout: float = 120.0,
    encoding: str = "lean",
) -> Plan:
    """`planning.plan` (`start_step` is now `step`)."""
    return plan(world, features, engine, start=start, step=start_step,
                battery_level=battery_level, encoding=encoding, workdir=workdir,
                timeout=timeout)  # fmt: skip


def check_mission(
    world: World,
    features: MissionFeatures,
    path: Sequence[Index3],
    waits: Sequence[int] | None = None,
    *,
    battery_level: int | None = None,
    start_step: int = 0,
    engine: Engine,
    workdir: Path,
    timeout: float = 120.0,
) -> CheckResult:
    """`planning.check` (`start_step` is now `step`)."""
    return check(world, features, engine, path, waits=waits, step=start_step,
                 battery_level=battery_level, workdir=workdir, timeout=timeout)  # fmt: skip
