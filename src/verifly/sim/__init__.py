"""verifly's built-in AirSim-compatible simulator (`verifly sim`).

In-process use::

    from verifly.sim import Scene, SceneBox, Simulator
    with Simulator(Scene(boxes=(SceneBox("Cube", (10, 0, -2), (2, 2, 4)),)), port=0,
                   clock_speed=50) as sim:
        client = cosysairsim.MultirotorClient(port=sim.port)
        ...

`SimWorld` is the same simulation without the server, stepped synchronously.
The simulator knows nothing about planning.
"""

from verifly.sim.binvox import read_binvox, write_binvox
from verifly.sim.errors import SimulatorError
from verifly.sim.physics import SimWorld
from verifly.sim.scene import (
    Scene,
    SceneBox,
    SceneEvent,
    SimConfig,
    VehicleParams,
    VehicleStart,
    WindConfig,
)
from verifly.sim.server import DEFAULT_HOST, DEFAULT_PORT, Simulator, VehicleState
from verifly.sim.trajectory import TrajectorySample, read_trajectory

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "Scene",
    "SceneBox",
    "SceneEvent",
    "SimConfig",
    "SimWorld",
    "Simulator",
    "SimulatorError",
    "TrajectorySample",
    "VehicleParams",
    "VehicleStart",
    "VehicleState",
    "WindConfig",
    "read_binvox",
    "read_trajectory",
    "write_binvox",
]
