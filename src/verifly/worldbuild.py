"""The one world construction: the World that `plan`, `check`, `fly` and sweeps plan in.

`verifly plan S` must show the first plan `verifly fly S` flies, so both build their World
here, the same way and in the same order:

1. **discover** the obstacles from the scenario's `fly.discovery` source (or the one
   asked for): `scene` (simulator objects whose names match `fly.object_pattern`),
   `voxel` (the simulator's voxel grid) or `file` (the scenario's own objects); then,
   for every source, drop what misses the box of operation and merge boxes closer than
   `fly.merging_distance` (`discovery`);
2. put them in the mission's World: the scenario's `box_safety_scaling` and the
   margin that covers the drone's radius (`discovery.mission_margin`);
3. add the **ground**: the grid layers below the start (`discovery.ground_box`).

Where the scene comes from. `fly` reads it from the simulator it flies in; `plan --airsim
HOST:PORT` connects to that simulator and reads it the same way. Without a simulator
(`plan`, `check`, a sweep's plan-only task) the scene is the built-in simulator's scene
of the scenario: `BuiltInScene` builds that simulator's world and answers the same
AirSim calls through the simulator's own API table in-process, with the same msgpack
round trip as the wire, so `SceneSource` and `VoxelSource` run unchanged on it and read
exactly what `fly` reads from `verifly sim` over loopback. It is the scene at the
simulator's start, before any scripted `[[events]]`: what the first plan sees. With real
AirSim the scene is only known by asking it, hence `plan --airsim`.

`world_summary` is the world's fingerprint (blocked points, start, goal, grid) that
`plan --json` and fly's `discovered` event both carry, so a test can tell they planned
in the same world.

It sits below the controller and the planner's callers (`api`, the CLI, `sweep`), with
`discovery` and `simclient`, because plan and fly share it: the controller imports it,
it imports no controller code.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgpack

from verifly.discovery import (
    GROUND_NAME,
    SceneSource,
    VoxelSource,
    file_boxes,
    ground_box,
    mission_world,
    populate,
)
from verifly.errors import InputError, SimulatorError
from verifly.jsondata import JsonObject
from verifly.simclient import AirSimClient
from verifly.world import Box, World

if TYPE_CHECKING:
    from verifly.scenario import Scenario

log = logging.getLogger("verifly.world")

Watcher = SceneSource | VoxelSource


class BuiltInScene(AirSimClient):
    """The built-in simulator's AirSim API over a scenario's scene, called in-process.

    No server and no physics thread: the simulator's world at its start, and its API
    table, which the server dispatches to. Arguments and answers go through msgpack as on
    the wire, so the client code above (`list_objects`, `object_box`,
    `create_voxel_grid`) reads what it would read from `verifly sim`.
    """

    def __init__(self, scenario: Scenario, voxel_dir: Path | None = None) -> None:
        from verifly.sim import Scene, SimWorld
        from verifly.sim.api import API_METHODS, AirSimApi

        # Deliberately not AirSimClient.__init__: there is no connection to make.
        self.host, self.port, self.vehicle = "built-in simulator", 0, ""
        self.rpc_timeout = 0.0
        self._closed = False
        api = AirSimApi(SimWorld(Scene.from_scenario(scenario)), _no_schedule, voxel_dir)
        self._table: dict[str, Callable[..., Any]] = {n: getattr(api, n) for n in API_METHODS}

    def call(
        self,
        method: str,
        *args: Any,
        timeout: float | None = None,
        expired: Callable[[], bool] | None = None,
    ) -> Any:
        """Call the simulator's own handler for `method`, arguments and answer via msgpack."""
        wire = msgpack.unpackb(msgpack.packb(list(args), default=_to_msgpack))
        try:
            answer = self._table[method](*wire)
        except SimulatorError as exc:
            raise SimulatorError(f"{self._where()}: {method}: {exc}") from None
        return msgpack.unpackb(msgpack.packb(answer))

    def _where(self) -> str:
        return "the built-in simulator's scene"

    def close(self) -> None:
        self._closed = True


def _no_schedule(fn: Callable[..., Any], *args: Any) -> None:
    """Moves are never called here; a scene read answers at once."""
    raise SimulatorError("the built-in scene answers scene calls only")


def _to_msgpack(obj: Any) -> Any:
    return obj.to_msgpack()  # cosysairsim's types, as msgpackrpc's own packer does


@dataclass
class DiscoveredWorld:
    """A World as discovery built it, with what the controller goes on to watch."""

    world: World
    source: str  # scene | voxel | file
    boxes: dict[str, Box]  # the discovered obstacles, filtered and merged, not inflated
    ids: dict[str, int]  # their object ids in `world`
    watcher: Watcher  # what the watcher keeps reading for changes
    first_reading: dict[str, Box]  # the watcher's first reading: changes count from it
    ground: Box | None

    @property
    def skipped(self) -> list[str]:
        """Scene objects whose pose stayed NaN (real AirSim), left out."""
        return list(getattr(self.watcher, "skipped", []))


def discover_world(
    scenario: Scenario,
    source: str | None = None,
    *,
    client: AirSimClient | None = None,
    out_dir: Path | None = None,
    voxel_res: float | None = None,
    ground: bool = True,
) -> DiscoveredWorld:
    """Discover the obstacles and build the world every command plans in (module doc).

    `source` defaults to the scenario's `fly.discovery`. `client` is the simulator to
    read (default: the built-in simulator's scene, `BuiltInScene`). Voxel grids are
    written in `out_dir` (default: a temporary folder, removed after reading).
    """
    name = source or scenario.fly.discovery
    with ExitStack() as stack:
        if out_dir is None and name == "voxel":
            out_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="verifly-")))
        if client is None:
            client = stack.enter_context(BuiltInScene(scenario, out_dir))
        watcher: Watcher
        if name == "scene":
            watcher = SceneSource(scenario)
            boxes = first = watcher.read(client)
            left_out = [o.name for o in scenario.objects if not watcher.matches(o.name)]
            if left_out and isinstance(client, BuiltInScene):  # the scene is the scenario's
                log.warning(
                    "%s: scenario object(s) %s do not match fly.object_pattern %r: "
                    "scene discovery does not see them as obstacles",
                    scenario.name, ", ".join(left_out), watcher.pattern,
                )  # fmt: skip
        elif name == "voxel":
            assert out_dir is not None
            watcher = VoxelSource(scenario, out_dir / "voxels.binvox", voxel_res)
            boxes = first = watcher.read(client)
        elif name == "file":
            # The file describes the static world; the scene is still watched for changes,
            # counted from its first reading (those objects are what the file stands for).
            watcher = SceneSource(scenario)
            boxes, first = file_boxes(scenario), watcher.read(client)
        else:
            raise InputError(f"unknown discovery source {name!r} (scene, voxel or file)")
    world = mission_world(scenario)
    ids = populate(world, boxes)
    slab = ground_box(scenario) if ground else None
    if slab is not None:
        world.add_object(slab, name=GROUND_NAME)
    return DiscoveredWorld(world, name, dict(boxes), ids, watcher, dict(first), slab)


def world_for(
    scenario: Scenario,
    source: str | None = None,
    *,
    client: AirSimClient | None = None,
    out_dir: Path | None = None,
    voxel_res: float | None = None,
    ground: bool = True,
) -> World:
    """The World `verifly fly` would plan its first path in (see `discover_world`)."""
    return discover_world(
        scenario, source, client=client, out_dir=out_dir, voxel_res=voxel_res, ground=ground
    ).world


def world_summary(world: World) -> JsonObject:
    """What identifies the world a plan was made in (JSON-ready)."""
    return {
        "fingerprint": world.fingerprint(),
        "blocked": int(world.blocked.sum()),
        "objects": sorted(world.names.values()),
        "margin_cm": world.safety_margin,
    }
