"""verifly: drone paths proved safe by probabilistic model checking.

The everyday calls live here; the `verifly` command is one client of them (`verifly.api`
has the details). A scenario is a bundled name or a TOML file:

    >>> import verifly
    >>> sc = verifly.load("demo")
    >>> p = verifly.plan(sc)                 # its run folder: ./runs/plan-TIME
    >>> p.moves, p.objective, p.value
    (39, 'min moves', 39.0)
    >>> p.path[0], p.path[-1]
    ((40, 51, 2), (70, 42, 2))
    >>> verifly.check(sc).free_points
    104856
    >>> verifly.load("demo.tom")
    Traceback (most recent call last):
    verifly.errors.ScenarioError: demo.tom: file not found

`verifly.fly(sc)` flies the mission in the built-in simulator (or `airsim="HOST:PORT"`)
and returns a `MissionResult`; `verifly.sweep(sc, seeds=range(30))` flies it once per
seed on Dask and tests the flights against the plan's guarantee (`SweepResult`).

Importing verifly imports none of its libraries: the names below are loaded when first
used, so `import verifly` costs milliseconds and the command's start-up stays light.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

from verifly.errors import (
    EngineError,
    InputError,
    ScenarioError,
    SimulatorError,
    UnreachableGoal,
    VeriflyError,
)

if TYPE_CHECKING:
    from verifly.api import CheckReport, SweepResult, check, fly, load, plan, sweep
    from verifly.controller.result import MissionResult
    from verifly.planning.result import Plan
    from verifly.scenario import Scenario

__version__ = "0.1.0"

__all__ = [
    "CheckReport",
    "EngineError",
    "InputError",
    "MissionResult",
    "Plan",
    "Scenario",
    "ScenarioError",
    "SimulatorError",
    "SweepResult",
    "UnreachableGoal",
    "VeriflyError",
    "__version__",
    "check",
    "fly",
    "load",
    "plan",
    "sweep",
]

# Where each lazily loaded name is defined.
_LAZY = {
    "load": "verifly.api",
    "plan": "verifly.api",
    "fly": "verifly.api",
    "sweep": "verifly.api",
    "check": "verifly.api",
    "CheckReport": "verifly.api",
    "SweepResult": "verifly.api",
    "MissionResult": "verifly.controller.result",
    "Plan": "verifly.planning.result",
    "Scenario": "verifly.scenario",
}


if not TYPE_CHECKING:  # a type checker reads the imports above, and knows no other name

    def __getattr__(name: str) -> object:
        module = _LAZY.get(name)
        if module is None:
            raise AttributeError(f"module 'verifly' has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        globals()[name] = value
        return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


class _Face(types.ModuleType):
    """`verifly.sweep` is the function, whichever is imported first.

    Importing the package `verifly.sweep` (as `from verifly.sweep import build_spec`
    does) makes the import system set the attribute `sweep` of this module to that
    package; that one assignment is ignored, so `verifly.sweep(...)` stays the call. The
    package is still `sys.modules["verifly.sweep"]`, reached by `from verifly.sweep ...`.
    """

    def __setattr__(self, name: str, value: object) -> None:
        if name in _LAZY and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Face
