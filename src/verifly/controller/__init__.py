"""The mission controller (the seed's main and object finder): discover, plan, fly, report.

    from verifly.controller import run_mission, MissionOptions, client_factory
    result = run_mission(scenario, client_factory=client_factory("127.0.0.1", 41451),
                         engine=engine, out_dir=Path("runs/fly"))

See `watcher`, `checker` and `pilot` for the three loops (`loop` for their contract,
`sync` for their synchronous twin), `strategies` for how each kind of plan is flown,
`state` for how they share state without deadlock, `discovery` for where obstacles come
from, `result` for what a mission leaves behind (`run_reader` reads it back).
"""

from verifly.controller.mission import MissionOptions, run_mission
from verifly.controller.result import MissionResult
from verifly.controller.state import Event, MissionState
from verifly.simclient import AirSimClient, Telemetry, client_factory, parse_address

__all__ = [
    "AirSimClient",
    "Event",
    "MissionOptions",
    "MissionResult",
    "MissionState",
    "Telemetry",
    "client_factory",
    "parse_address",
    "run_mission",
]
