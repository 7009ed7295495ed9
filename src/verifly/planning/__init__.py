"""Planning: one front door for every mission, one result type.

`plan(world, mission, engine, ...)` returns a `Plan` (a `SchedulePlan` or `PolicyPlan`
where the mission needs one); `check(...)` says whether a plan can still be flown;
`choose` names the model and objective `plan` uses. Modules: `features` (the
`Mission`), `front` (the door), `path` / `schedule` / `policy` (one per kind of plan),
`checks`, `result` (the types and their JSON), `schema` (the JSON Schema), `common`.
"""

from verifly.model.features import Mission
from verifly.planning.front import Route, auto_encoding, check, choose, kind_of, model_of, plan
from verifly.planning.result import (
    CheckResult,
    Plan,
    PolicyPlan,
    SchedulePlan,
    next_move,
    progress_of,
)

__all__ = [
    "CheckResult",
    "Mission",
    "Plan",
    "PolicyPlan",
    "Route",
    "SchedulePlan",
    "auto_encoding",
    "check",
    "choose",
    "kind_of",
    "model_of",
    "next_move",
    "plan",
    "progress_of",
]
