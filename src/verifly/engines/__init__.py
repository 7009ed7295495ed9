"""Model-checking engines behind one contract (`base`), each declaring what it solves
(`Capabilities`), picked by `resolve_engine` for what a mission needs (`Needs`)."""

from verifly.engines.base import Capabilities, Engine, EngineResult, Needs, PrismModel
from verifly.engines.resolve import (
    ENGINE_NAMES,
    make_engine,
    mission_needs,
    resolve_engine,
)

__all__ = [
    "ENGINE_NAMES",
    "Capabilities",
    "Engine",
    "EngineResult",
    "Needs",
    "PrismModel",
    "make_engine",
    "mission_needs",
    "resolve_engine",
]
