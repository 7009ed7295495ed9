"""The AirSim RPC surface: method names, argument order and msgpack shapes.

`AirSimApi` translates between AirSim's wire shapes (`{"x_val": ...}` vectors, poses,
MultirotorState, CollisionInfo ...) and `SimWorld`. The server calls only the names in
`API_METHODS` (an explicit table, never `getattr` on a request's name), so nothing else on
this object - helpers, private state, dunder attributes - is reachable over the wire.

Every method accepts, and ignores, trailing arguments beyond the ones it uses, because
the two supported clients (cosysairsim 3.5, airsim 1.8.1) append different extras.
Moves return `msgpackrpc.server.AsyncResult`: the server answers them when the world's
step calls their completion, while it keeps serving other requests.

Frames: vehicle kinematics, poses and move targets are NED metres relative to that
vehicle's start; scene objects, collision positions and voxel-grid centres are in the
world NED frame (origin at the main vehicle's start), as in AirSim.

One module though over 400 lines: it is the one table of the AirSim RPC surface
(names, argument order, msgpack shapes), kept whole so it can be read against AirSim's
own `client.py` line by line.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Callable
from pathlib import Path

from msgpackrpc.server import AsyncResult

from verifly.sim.binvox import binvox_bytes
from verifly.sim.errors import SimulatorError
from verifly.sim.physics import SimWorld
from verifly.sim.scene import SceneBox, Vec3
from verifly.sim.vehicle import Vehicle
from verifly.triples import index3, vec3

log = logging.getLogger("verifly.sim")

SERVER_VERSION = 4  # cosysairsim 3.5 requires >= 4; airsim 1.8.1 requires >= 1
MIN_CLIENT_VERSION = 1  # both clients report >= 1
HOME_GEO = (47.641468, -122.140165, 122.0)  # AirSim's default OriginGeopoint
EARTH_RADIUS = 6378137.0

API_METHODS: tuple[str, ...] = (
    "ping",
    "getServerVersion",
    "getMinRequiredClientVersion",
    "reset",
    "enableApiControl",
    "isApiControlEnabled",
    "armDisarm",
    "takeoff",
    "land",
    "hover",
    "moveToPosition",
    "moveToZ",
    "moveOnPath",
    "moveByVelocity",
    "moveByVelocityZ",
    "cancelLastTask",
    "getMultirotorState",
    "simGetGroundTruthKinematics",
    "simGetVehiclePose",
    "simGetCollisionInfo",
    "simListSceneObjects",
    "simGetObjectPose",
    "simGetObjectScale",
    "simSetObjectPose",
    "simSetObjectScale",
    "simSpawnObject",
    "simDestroyObject",
    "simCreateVoxelGrid",
    "simPause",
    "simIsPaused",
    "simIsPause",
    "simContinueForTime",
    "simContinueForFrames",
    "listVehicles",
    "getHomeGeoPoint",
    "getSettingsString",
)

NO_TIMEOUT = 3e38

# A value as msgpack decoded it off the wire: untrusted, so typed `object`; every method
# checks its arguments (`_num`, `_vec`, `_name`, ...) before it uses them.
Wire = object


def _num(value: Wire, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SimulatorError(f"{what} must be a number, got {value!r}")
    return float(value)


def _vec(value: Wire, what: str) -> Vec3:
    """A Vector3r from the wire ({"x_val", "y_val", "z_val"}) as a finite tuple."""
    if isinstance(value, dict):
        try:
            raw = (value["x_val"], value["y_val"], value["z_val"])
        except KeyError as exc:
            raise SimulatorError(f"{what}: missing {exc.args[0]}") from None
    elif isinstance(value, list | tuple) and len(value) == 3:
        raw = tuple(value)
    else:
        raise SimulatorError(f"{what} must be a Vector3r, got {value!r}")
    out = vec3(_num(v, what) for v in raw)
    if not all(math.isfinite(v) for v in out):
        raise SimulatorError(f"{what} must be finite, got {out}")
    return out


def _follow(method: str, drivetrain: Wire, lookahead: Wire, adaptive_lookahead: Wire) -> None:
    """AirSim's path-following arguments, checked as AirSim's types take them.

    `drivetrain` is DrivetrainType (0 MaxDegreeOfFreedom, 1 ForwardOnly: the vehicle
    turns to face its motion); `lookahead` is -1 (automatic, from the speed) or a
    positive distance in metres, `adaptive_lookahead` a factor. The simulated vehicle is
    a point mass without yaw, so the drivetrain changes nothing of where it flies, and
    its follower aims at the waypoints themselves (slowing for corners), which is the
    limit of a small lookahead; see the README's flight section.
    """
    if isinstance(drivetrain, bool) or drivetrain not in (0, 1):
        raise SimulatorError(f"{method}: drivetrain must be 0 or 1, got {drivetrain!r}")
    ahead = _num(lookahead, f"{method}: lookahead")
    if not (ahead == -1 or (math.isfinite(ahead) and ahead > 0)):
        raise SimulatorError(f"{method}: lookahead must be -1 or positive, got {lookahead!r}")
    factor = _num(adaptive_lookahead, f"{method}: adaptive_lookahead")
    if not math.isfinite(factor):
        raise SimulatorError(f"{method}: adaptive_lookahead must be finite")


def _name(value: Wire, what: str = "vehicle_name") -> str:
    if not isinstance(value, str):
        raise SimulatorError(f"{what} must be a string, got {value!r}")
    return value


def _v(p: Vec3) -> dict[str, float]:
    return {"x_val": float(p[0]), "y_val": float(p[1]), "z_val": float(p[2])}


_NAN = float("nan")
_IDENTITY = {"w_val": 1.0, "x_val": 0.0, "y_val": 0.0, "z_val": 0.0}
_NAN_POSE = {
    "position": _v((_NAN, _NAN, _NAN)),
    "orientation": {"w_val": _NAN, "x_val": _NAN, "y_val": _NAN, "z_val": _NAN},
}


def _pose(p: Vec3) -> dict[str, object]:
    return {"position": _v(p), "orientation": dict(_IDENTITY)}


class AirSimApi:
    """The AirSim API of one `SimWorld`; only `API_METHODS` are served."""

    def __init__(
        self,
        world: SimWorld,
        schedule: Callable[..., None],
        voxel_dir: Path | None = None,
        voxel_anywhere: bool = False,
    ) -> None:
        # `schedule(fn, *args)` runs fn on the server's loop (thread-safe), for AsyncResults.
        self._world = world
        self._schedule = schedule
        self._voxel_dir = voxel_dir
        self._voxel_anywhere = voxel_anywhere
        self._voxel_written: set[Path] = set()  # files this server made: it may rewrite them

    def _later(self, what: str) -> tuple[AsyncResult, Callable[[bool], None]]:
        result = AsyncResult()

        def done(ok: bool) -> None:
            self._schedule(result.set_result, bool(ok))

        return result, done

    # -- connection ---------------------------------------------------------------------

    def ping(self, *_: Wire) -> bool:
        return True

    def getServerVersion(self, *_: Wire) -> int:
        return SERVER_VERSION

    def getMinRequiredClientVersion(self, *_: Wire) -> int:
        return MIN_CLIENT_VERSION

    def reset(self, *_: Wire) -> None:
        self._world.reset()

    def getSettingsString(self, *_: Wire) -> str:
        return '{"SettingsVersion": 1.2, "SimMode": "Multirotor"}'

    def listVehicles(self, *_: Wire) -> list[str]:
        return list(self._world.vehicles)

    # -- control ------------------------------------------------------------------------

    def enableApiControl(self, is_enabled: Wire, vehicle_name: Wire = "", *_: Wire) -> None:
        self._world.set_api_control(_name(vehicle_name), bool(is_enabled))

    def isApiControlEnabled(self, vehicle_name: Wire = "", *_: Wire) -> bool:
        return self._world.vehicle(_name(vehicle_name)).api_enabled

    def armDisarm(self, arm: Wire, vehicle_name: Wire = "", *_: Wire) -> bool:
        self._world.vehicle(_name(vehicle_name)).armed = bool(arm)
        return True

    def takeoff(self, timeout_sec: Wire = 20, vehicle_name: Wire = "", *_: Wire) -> AsyncResult:
        result, done = self._later("takeoff")
        self._world.takeoff(_name(vehicle_name), _num(timeout_sec, "timeout_sec"), done)
        return result

    def land(self, timeout_sec: Wire = 60, vehicle_name: Wire = "", *_: Wire) -> AsyncResult:
        result, done = self._later("land")
        self._world.land(_name(vehicle_name), _num(timeout_sec, "timeout_sec"), done)
        return result

    def hover(self, vehicle_name: Wire = "", *_: Wire) -> AsyncResult:
        result, done = self._later("hover")
        self._world.hover(_name(vehicle_name), done)
        return result

    def cancelLastTask(self, vehicle_name: Wire = "", *_: Wire) -> None:
        self._world.hover(_name(vehicle_name))

    def moveToPosition(
        self,
        x: Wire,
        y: Wire,
        z: Wire,
        velocity: Wire,
        timeout_sec: Wire = NO_TIMEOUT,
        drivetrain: Wire = 0,
        yaw_mode: Wire = None,
        lookahead: Wire = -1,
        adaptive_lookahead: Wire = 1,
        vehicle_name: Wire = "",
        *_: Wire,
    ) -> AsyncResult:
        target = _vec((x, y, z), "moveToPosition target")
        _follow("moveToPosition", drivetrain, lookahead, adaptive_lookahead)
        result, done = self._later("moveToPosition")
        self._world.move_path(
            _name(vehicle_name),
            [target],
            _num(velocity, "velocity"),
            _num(timeout_sec, "timeout_sec"),
            done,
            "moveToPosition",
        )
        return result

    def moveToZ(
        self,
        z: Wire,
        velocity: Wire,
        timeout_sec: Wire = NO_TIMEOUT,
        yaw_mode: Wire = None,
        lookahead: Wire = -1,
        adaptive_lookahead: Wire = 1,
        vehicle_name: Wire = "",
        *_: Wire,
    ) -> AsyncResult:
        v = self._world.vehicle(_name(vehicle_name))
        x, y, _z = v.local(v.pos)
        return self.moveToPosition(x, y, z, velocity, timeout_sec, 0, None, -1, 1, vehicle_name)

    def moveOnPath(
        self,
        path: Wire,
        velocity: Wire,
        timeout_sec: Wire = NO_TIMEOUT,
        drivetrain: Wire = 0,
        yaw_mode: Wire = None,
        lookahead: Wire = -1,
        adaptive_lookahead: Wire = 1,
        vehicle_name: Wire = "",
        *_: Wire,
    ) -> AsyncResult:
        if not isinstance(path, list | tuple):
            raise SimulatorError(f"moveOnPath: path must be a list of Vector3r, got {path!r}")
        points = [_vec(p, f"moveOnPath path[{i}]") for i, p in enumerate(path)]
        _follow("moveOnPath", drivetrain, lookahead, adaptive_lookahead)
        result, done = self._later("moveOnPath")
        self._world.move_path(
            _name(vehicle_name),
            points,
            _num(velocity, "velocity"),
            _num(timeout_sec, "timeout_sec"),
            done,
            "moveOnPath",
        )
        return result

    def moveByVelocity(
        self,
        vx: Wire,
        vy: Wire,
        vz: Wire,
        duration: Wire,
        drivetrain: Wire = 0,
        yaw_mode: Wire = None,
        vehicle_name: Wire = "",
        *_: Wire,
    ) -> AsyncResult:
        vel = _vec((vx, vy, vz), "moveByVelocity velocity")
        result, done = self._later("moveByVelocity")
        self._world.move_velocity(_name(vehicle_name), vel, _num(duration, "duration"), done)
        return result

    def moveByVelocityZ(
        self,
        vx: Wire,
        vy: Wire,
        z: Wire,
        duration: Wire,
        drivetrain: Wire = 0,
        yaw_mode: Wire = None,
        vehicle_name: Wire = "",
        *_: Wire,
    ) -> AsyncResult:
        # Approximation: hold z with a proportional vertical speed (1/s gain).
        v = self._world.vehicle(_name(vehicle_name))
        vz = (_num(z, "z") - v.local(v.pos)[2]) * 1.0
        return self.moveByVelocity(vx, vy, vz, duration, drivetrain, yaw_mode, vehicle_name)

    # -- state --------------------------------------------------------------------------

    def _kinematics(self, v: Vehicle) -> dict[str, object]:
        return {
            "position": _v(v.local(v.pos)),
            "orientation": dict(_IDENTITY),
            "linear_velocity": _v(v.vel),
            "angular_velocity": _v((0.0, 0.0, 0.0)),
            "linear_acceleration": _v(v.accel),
            "angular_acceleration": _v((0.0, 0.0, 0.0)),
        }

    def _collision(self, v: Vehicle) -> dict[str, object]:
        c = v.collision
        if c is None:
            return {
                "has_collided": False,
                "normal": _v((0.0, 0.0, 0.0)),
                "impact_point": _v((0.0, 0.0, 0.0)),
                "position": _v((0.0, 0.0, 0.0)),
                "penetration_depth": 0.0,
                "time_stamp": 0,
                "object_name": "",
                "object_id": -1,
            }
        return {
            "has_collided": True,
            "normal": _v(c.normal),
            "impact_point": _v(c.impact_point),
            "position": _v(c.position),
            "penetration_depth": float(c.penetration_depth),
            "time_stamp": int(c.time_stamp),
            "object_name": c.object_name,
            "object_id": int(c.object_id),
        }

    def _geo(self, local: Vec3) -> dict[str, float]:
        lat0, lon0, alt0 = HOME_GEO
        lat = lat0 + math.degrees(local[0] / EARTH_RADIUS)
        lon = lon0 + math.degrees(local[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
        return {"latitude": lat, "longitude": lon, "altitude": alt0 - local[2]}

    def getMultirotorState(self, vehicle_name: Wire = "", *_: Wire) -> dict[str, object]:
        v = self._world.vehicle(_name(vehicle_name))
        return {
            "collision": self._collision(v),
            "kinematics_estimated": self._kinematics(v),
            "gps_location": self._geo(v.local(v.pos)),
            "timestamp": self._world.clock.now_ns,
            "landed_state": 0 if v.landed else 1,
            "rc_data": {"timestamp": 0, "is_initialized": False, "is_valid": False},
            "ready": True,
            "ready_message": "",
            "can_arm": True,
        }

    def simGetGroundTruthKinematics(self, vehicle_name: Wire = "", *_: Wire) -> dict[str, object]:
        return self._kinematics(self._world.vehicle(_name(vehicle_name)))

    def getHomeGeoPoint(self, vehicle_name: Wire = "", *_: Wire) -> dict[str, float]:
        self._world.vehicle(_name(vehicle_name))
        return self._geo((0.0, 0.0, 0.0))

    def simGetVehiclePose(self, vehicle_name: Wire = "", *_: Wire) -> dict[str, object]:
        v = self._world.vehicle(_name(vehicle_name))
        return _pose(v.local(v.pos))

    def simGetCollisionInfo(self, vehicle_name: Wire = "", *_: Wire) -> dict[str, object]:
        return self._collision(self._world.vehicle(_name(vehicle_name)))

    # -- scene --------------------------------------------------------------------------

    def simListSceneObjects(self, name_regex: Wire = ".*", *_: Wire) -> list[str]:
        try:
            pattern = re.compile(_name(name_regex, "name_regex"))
        except re.error as exc:
            raise SimulatorError(f"simListSceneObjects: bad regex {name_regex!r}: {exc}") from None
        return [n for n in self._world.objects.names() if pattern.fullmatch(n)]

    def simGetObjectPose(self, object_name: Wire, ned: Wire = True, *_: Wire) -> dict[str, object]:
        box = self._world.objects.get(_name(object_name, "object_name"))
        if box is None:
            return {k: dict(v) for k, v in _NAN_POSE.items()}
        c = box.center
        return _pose(c if ned else (c[0], c[1], -c[2]))

    def simGetObjectScale(self, object_name: Wire, *_: Wire) -> dict[str, float]:
        box = self._world.objects.get(_name(object_name, "object_name"))
        return _v(box.size if box is not None else (_NAN, _NAN, _NAN))

    def simSetObjectPose(
        self, object_name: Wire, pose: Wire, teleport: Wire = True, *_: Wire
    ) -> bool:
        if not isinstance(pose, dict):
            raise SimulatorError(f"simSetObjectPose: pose must be a Pose, got {pose!r}")
        center = _vec(pose.get("position"), "simSetObjectPose pose.position")
        return self._world.move_object(_name(object_name, "object_name"), center)

    def simSetObjectScale(self, object_name: Wire, scale_vector: Wire, *_: Wire) -> bool:
        size = _vec(scale_vector, "simSetObjectScale scale")
        if min(size) < 0:
            raise SimulatorError("simSetObjectScale: scale must not be negative")
        return self._world.scale_object(_name(object_name, "object_name"), size)

    def simSpawnObject(
        self,
        object_name: Wire,
        asset_name: Wire,
        pose: Wire,
        scale: Wire,
        physics_enabled: Wire = False,
        is_blueprint: Wire = False,
        *_: Wire,
    ) -> str:
        name = _name(object_name, "object_name")
        if not name:
            raise SimulatorError("simSpawnObject: object_name must not be empty")
        _name(asset_name, "asset_name")  # any asset spawns a box
        if not isinstance(pose, dict):
            raise SimulatorError(f"simSpawnObject: pose must be a Pose, got {pose!r}")
        center = _vec(pose.get("position"), "simSpawnObject pose.position")
        size = _vec(scale, "simSpawnObject scale")
        if min(size) < 0:
            raise SimulatorError("simSpawnObject: scale must not be negative")
        return self._world.spawn(name, SceneBox(name, center, size))

    def simDestroyObject(self, object_name: Wire, *_: Wire) -> bool:
        return self._world.destroy(_name(object_name, "object_name"))

    def simCreateVoxelGrid(
        self, position: Wire, x: Wire, y: Wire, z: Wire, res: Wire, of: Wire, *_: Wire
    ) -> bool:
        center = _vec(position, "simCreateVoxelGrid position")
        sizes = vec3(_num(v, "simCreateVoxelGrid size") for v in (x, y, z))
        r = _num(res, "res")
        if not r > 0 or min(sizes) <= 0:
            raise SimulatorError("simCreateVoxelGrid: sizes and res must be positive")
        counts = index3(int(s / r) for s in sizes)
        if counts[0] * counts[1] * counts[2] > 50_000_000:
            raise SimulatorError(f"simCreateVoxelGrid: {counts} cells is too many")
        path = self._voxel_path(_name(of, "of"))
        occ = self._world.objects.occupancy(center, counts, r)
        data = binvox_bytes(occ, sizes)
        try:
            if self._voxel_anywhere:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
            else:
                self._write_confined(path, data)
        except FileExistsError:
            raise SimulatorError(
                f"simCreateVoxelGrid: {of!r} exists and was not written by this simulator; "
                "refusing to replace it (verifly sim --voxel-anywhere allows it)"
            ) from None
        except OSError as exc:
            log.warning("simCreateVoxelGrid: cannot write %s: %s", path, exc)
            return False
        log.info("voxel grid %s cells written to %s", counts, path)
        return True

    def _voxel_path(self, of: str) -> Path:
        """Where a client's file name points; inside the output folder unless anywhere.

        AirSim writes wherever it is told, as the simulator's user; here the API has no
        authentication, so by default a client may only create files in the run folder.
        """
        if not of:
            raise SimulatorError("simCreateVoxelGrid: empty output file name")
        if self._voxel_anywhere:
            p = Path(of).expanduser()
            return (p if p.is_absolute() else (self._voxel_dir or Path.cwd()) / p).resolve()
        if self._voxel_dir is None:
            raise SimulatorError(
                "simCreateVoxelGrid: this simulator has no output folder to write voxel grids "
                "in (give it out_dir / --out)"
            )
        base = self._voxel_dir.resolve()
        p = Path(of)
        p = (p if p.is_absolute() else base / p).resolve()  # symlinks followed, then checked
        if not p.is_relative_to(base) or p == base:
            raise SimulatorError(
                f"simCreateVoxelGrid: {of!r} is outside the output directory {base} "
                "(verifly sim --voxel-anywhere allows other paths)"
            )
        return p

    def _write_confined(self, path: Path, data: bytes) -> None:
        """Create `path` anew (never through a link), or replace a file this server wrote."""
        path.parent.mkdir(parents=True, exist_ok=True)
        if path in self._voxel_written:
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            with open(tmp, "xb") as f:
                f.write(data)
            os.replace(tmp, path)
            return
        with open(path, "xb") as f:  # O_EXCL: an existing file (or link) is refused
            f.write(data)
        self._voxel_written.add(path)

    # -- time ---------------------------------------------------------------------------

    def simPause(self, is_paused: Wire, *_: Wire) -> None:
        self._world.clock.pause(bool(is_paused))

    def simIsPaused(self, *_: Wire) -> bool:
        return self._world.clock.paused

    def simIsPause(self, *_: Wire) -> bool:
        return self._world.clock.paused

    def simContinueForTime(self, seconds: Wire, *_: Wire) -> None:
        self._world.clock.continue_for(max(0.0, _num(seconds, "seconds")))

    def simContinueForFrames(self, frames: Wire, *_: Wire) -> None:
        # No renderer here: a frame is one physics step.
        n = int(_num(frames, "frames"))
        self._world.clock.continue_for(max(0, n) * self._world.clock.step)
