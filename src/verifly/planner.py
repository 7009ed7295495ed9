"""Deprecated: the old plain-path door, kept only until the issue-12 branches are merged.

Other branches of this session (controller strategies, compose, engines, pmax) still
import these names; each is the new `verifly.planning` underneath. New code calls
`planning.plan` / `planning.check`; delete this module once nothing imports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from verifly.engines.base import Engine
from verifly.planning import CheckResult, Plan, auto_encoding, check, plan
from verifly.world import Index3, World

__all__ = ["CheckResult", "Plan", "auto_encoding", "check_path", "plan_path"]


def plan_path(
    world: World,
    *,
    start: Index3 | None = None,
    engine: Engine,
    encoding: str = "lean",
    kind: str = "basic",
    workdir: Path,
    timeout: float = 120.0,
) -> Plan:
    """`planning.plan` with no mission feature (`kind` follows from `start`)."""
    del kind
    return plan(world, None, engine, start=start, encoding=encoding, workdir=workdir,
                timeout=timeout)  # fmt: skip


def check_path(
    world: World, path: Sequence[Index3], *, engine: Engine, workdir: Path, timeout: float = 120.0
) -> CheckResult:
    """`planning.check` of a path with no mission feature."""
    return check(world, None, engine, path, workdir=workdir, timeout=timeout)
