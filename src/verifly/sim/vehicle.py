"""A point-mass multirotor with a SimpleFlight-like position/velocity controller.

State is world-NED position and ground velocity. The controller turns the active command
into a desired ground velocity (capped by max speed, braking so it can stop at the goal or
slow for a corner with max acceleration), subtracts its own lagging estimate of the wind,
and the air velocity then moves toward that by at most `max_acceleration * dt` per step.
So steady wind is trimmed out after about a second and gusts push the vehicle off its
line, like a real position controller.

Commands mirror AirSim's: a move completes (its `done` callback gets True) on arrival, or
gets False when it times out, is preempted by a newer command, or the vehicle collides.
After a move the vehicle holds the last goal; after `moveByVelocity` it keeps the last
velocity until `command_timeout` passes without a new command, then hovers (SimpleFlight's
`api_goal_timeout`); with `command_timeout=None` the setpoint is kept.

The ground is the horizontal plane through each vehicle's start: it cannot descend below
its start height (touching the ground is not a collision, and is where it is "landed").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from verifly.sim.scene import ObjectStore, Vec3, VehicleParams

Done = Callable[[bool], None]


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _mul(a: Vec3, k: float) -> Vec3:
    return (a[0] * k, a[1] * k, a[2] * k)


def _norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _clip(a: Vec3, limit: float) -> Vec3:
    n = _norm(a)
    return _mul(a, limit / n) if n > limit else a


@dataclass
class Command:
    """One API command in flight (world NED waypoints or a velocity)."""

    kind: str  # "path" | "velocity" | "hover"
    waypoints: list[Vec3] = field(default_factory=list)
    speed: float = 0.0
    velocity: Vec3 = (0.0, 0.0, 0.0)
    end_step: int | None = None  # velocity commands: when the duration ends
    deadline_step: int | None = None  # timeout
    done: Done | None = None
    index: int = 0
    landing: bool = False

    def finish(self, ok: bool) -> None:
        cb, self.done = self.done, None
        if cb is not None:
            cb(ok)


@dataclass
class Collision:
    """The last collision, in AirSim's CollisionInfo terms (world NED, ns time stamp)."""

    object_name: str
    object_id: int
    position: Vec3
    impact_point: Vec3
    normal: Vec3
    penetration_depth: float
    time_stamp: int


class Vehicle:
    """One multirotor: state, limits, the active command and its collision record."""

    def __init__(self, name: str, start: Vec3, params: VehicleParams) -> None:
        self.name = name
        self.start = start
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Back to the start, landed, no API control (AirSim's reset)."""
        command: Command | None = getattr(self, "command", None)  # None on the first reset
        if command is not None:
            command.finish(False)
        self.pos: Vec3 = self.start
        self.vel: Vec3 = (0.0, 0.0, 0.0)
        self.accel: Vec3 = (0.0, 0.0, 0.0)
        self.wind_estimate: Vec3 = (0.0, 0.0, 0.0)
        self.api_enabled = False
        self.armed = False
        self.command: Command | None = None
        self.hold: Vec3 | None = None  # position setpoint when no command runs
        self.hold_velocity: Vec3 | None = None  # velocity setpoint after moveByVelocity
        self.last_command_step = 0
        self.collision: Collision | None = None
        self.contacts: set[str] = set()

    @property
    def ground_z(self) -> float:
        return self.start[2]

    @property
    def landed(self) -> bool:
        return self.pos[2] >= self.ground_z - 0.02 and _norm(self.vel) < 0.1

    def local(self, p: Vec3) -> Vec3:
        """World NED to this vehicle's API frame (relative to its start)."""
        return _sub(p, self.start)

    def world(self, p: Vec3) -> Vec3:
        return _add(p, self.start)

    def command_now(self, cmd: Command, step: int) -> None:
        """Start `cmd`; a running command is preempted (its done gets False)."""
        old, self.command = self.command, cmd
        if old is not None:
            old.finish(False)
        self.hold = None
        self.hold_velocity = None
        self.last_command_step = step

    def _settle(self, step: int) -> None:
        """No command any more: hold the position reached (or braking toward it)."""
        self.command = None
        self.hold = self.pos
        self.hold_velocity = None
        self.last_command_step = step

    def _toward(self, target: Vec3, speed: float) -> Vec3:
        d = _sub(target, self.pos)
        dist = _norm(d)
        if dist < 1e-9:
            return (0.0, 0.0, 0.0)
        limit = min(speed, math.sqrt(2.0 * self.params.max_acceleration * dist))
        return _mul(d, limit / dist)

    def _path_velocity(self, cmd: Command, dt: float) -> Vec3:
        wps = cmd.waypoints
        a = self.params.max_acceleration
        last = len(wps) - 1
        reach = max(self.params.arrive_tolerance, _norm(self.vel) * dt)
        while cmd.index < last and _norm(_sub(wps[cmd.index], self.pos)) <= reach:
            cmd.index += 1
        target = wps[cmd.index]
        d = _sub(target, self.pos)
        dist = _norm(d)
        if dist < 1e-9:
            return (0.0, 0.0, 0.0)
        remaining = dist + sum(_norm(_sub(wps[i + 1], wps[i])) for i in range(cmd.index, last))
        limit = min(cmd.speed, math.sqrt(2.0 * a * remaining))
        if cmd.index < last:  # slow for the corner: full speed straight on, stop at 90 deg+
            nxt = _sub(wps[cmd.index + 1], target)
            n = _norm(nxt)
            cos = (d[0] * nxt[0] + d[1] * nxt[1] + d[2] * nxt[2]) / (dist * n) if n else 1.0
            corner = cmd.speed * max(0.0, cos)
            limit = min(limit, math.sqrt(corner * corner + 2.0 * a * dist))
        return _mul(d, limit / dist)

    def step(
        self, dt: float, step: int, objects: ObjectStore, wind: Vec3, now_ns: int
    ) -> Collision | None:
        """Advance one physics step; returns a new collision if one happened.

        In order: expire timed-out commands, the controller's desired velocity, the
        motion it gets through the wind, the collision test, then the command's end.
        """
        cmd = self._expire(dt, step)
        idle = (
            cmd is None
            and self.hold_velocity is None
            and self.landed
            and (self.hold is None or self.hold[2] >= self.ground_z - 0.02)
        )
        desired = self._desired(cmd, dt)
        new, vel = self._move(desired, idle, cmd is None, wind, dt)
        touching = set(objects.touching(new, self.params.radius))
        fresh = touching - self.contacts
        if fresh:
            return self._collide(new, fresh, objects, dt, step, now_ns)
        self.accel = _mul(_sub(vel, self.vel), 1.0 / dt)
        self.pos, self.vel = new, vel
        self.contacts = touching
        self._complete(step)
        return None

    def _expire(self, dt: float, step: int) -> Command | None:
        """End a command past its deadline, and a velocity setpoint past `command_timeout`;
        the command still running."""
        p = self.params
        cmd = self.command
        if cmd is not None and cmd.deadline_step is not None and step >= cmd.deadline_step:
            cmd.finish(False)
            self._settle(step)
            cmd = None
        if (
            cmd is None
            and self.hold_velocity is not None
            and p.command_timeout is not None
            and (step - self.last_command_step) * dt >= p.command_timeout
        ):
            self._settle(step)  # SimpleFlight: no API goal for a while -> hover
        return cmd

    def _desired(self, cmd: Command | None, dt: float) -> Vec3:
        """The ground velocity the controller wants: the command's, else the setpoint's."""
        p = self.params
        if cmd is not None and cmd.landing:
            return (0.0, 0.0, cmd.speed)  # straight down until touch-down
        if cmd is not None and cmd.kind == "path":
            return self._path_velocity(cmd, dt)
        if cmd is not None and cmd.kind == "velocity":
            return _clip(cmd.velocity, p.max_speed)
        if cmd is not None and cmd.kind == "hover":
            return (0.0, 0.0, 0.0)
        if self.hold_velocity is not None:
            return _clip(self.hold_velocity, p.max_speed)
        if self.hold is not None:
            return self._toward(self.hold, p.max_speed)
        return (0.0, 0.0, 0.0)

    def _move(
        self, desired: Vec3, idle: bool, holding: bool, wind: Vec3, dt: float
    ) -> tuple[Vec3, Vec3]:
        """(position, velocity) after `dt`: the air velocity turned toward `desired` less
        the wind estimate, at most `max_acceleration`; never below the ground."""
        p = self.params
        # The controller's wind estimate lags the real wind (time constant 1 s).
        self.wind_estimate = _add(
            self.wind_estimate, _mul(_sub(wind, self.wind_estimate), min(1.0, dt))
        )
        if not idle:
            air = _sub(self.vel, wind)
            air_goal = _clip(_sub(desired, self.wind_estimate), p.max_speed)
            air = _add(air, _clip(_sub(air_goal, air), p.max_acceleration * dt))
            vel = _add(air, wind)
        else:  # on the ground, motors idle: wind does not move it
            vel = (0.0, 0.0, 0.0)
        new = _add(self.pos, _mul(vel, dt))
        if new[2] > self.ground_z:
            new = (new[0], new[1], self.ground_z)
            vel = (vel[0], vel[1], min(0.0, vel[2]))
        if self.hold is not None and holding:
            err = _norm(_sub(self.hold, new))
            if err < 1e-3 and _norm(vel) < p.max_acceleration * dt and _norm(wind) == 0:
                new, vel = self.hold, (0.0, 0.0, 0.0)
        return new, vel

    def _collide(
        self,
        new: Vec3,
        fresh: set[str],
        objects: ObjectStore,
        dt: float,
        step: int,
        now_ns: int,
    ) -> Collision:
        """A new contact: record the deepest, stop dead, fail the running command."""
        radius = self.params.radius
        contact = max(
            (objects.contact(n, new, radius) for n in fresh),
            key=lambda c: c.penetration_depth,
        )
        if not (set(objects.touching(self.pos, radius)) & fresh):
            new = self.pos  # stop just outside the box it ran into
        self.collision = Collision(
            object_name=contact.name,
            object_id=contact.object_id,
            position=new,
            impact_point=contact.impact_point,
            normal=contact.normal,
            penetration_depth=contact.penetration_depth,
            time_stamp=now_ns,
        )
        self.accel = _mul(_sub((0.0, 0.0, 0.0), self.vel), 1.0 / dt)
        self.pos, self.vel = new, (0.0, 0.0, 0.0)
        self.contacts = set(objects.touching(new, radius))
        if self.command is not None:
            self.command.finish(False)
        self._settle(step)
        return self.collision

    def _complete(self, step: int) -> None:
        """Answer the running command if this step ended it (landed, arrived, ran out)."""
        cmd = self.command
        if cmd is None:
            return
        if cmd.landing:
            if self.pos[2] >= self.ground_z - 1e-9:
                # Touch-down: on the ground and at rest before the answer goes out, so a
                # state read right after it says Landed (not whether the last step
                # happened to end exactly on the ground, still descending).
                self.pos = (self.pos[0], self.pos[1], self.ground_z)
                self.vel = self.accel = (0.0, 0.0, 0.0)
                cmd.finish(True)
                self._settle(step)
                self.hold = None
        elif cmd.kind == "path" and cmd.index == len(cmd.waypoints) - 1:
            if _norm(_sub(cmd.waypoints[-1], self.pos)) <= self.params.arrive_tolerance:
                target = cmd.waypoints[-1]
                cmd.finish(True)
                self._settle(step)
                self.hold = target
        elif cmd.kind == "velocity" and cmd.end_step is not None and step >= cmd.end_step:
            cmd.finish(True)
            self.command = None
            self.hold_velocity = cmd.velocity
            self.last_command_step = step
        elif cmd.kind == "hover" and _norm(self.vel) < 0.05:
            cmd.finish(True)
            self._settle(step)
