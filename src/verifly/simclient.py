"""The only code that speaks AirSim: a thin wrapper over cosysairsim.

Below both the controller, which flies through it, and the world construction
(`verifly.worldbuild`), which reads a simulator's scene through it for `plan --airsim`
as for `fly`.

Why a wrapper. `cosysairsim.MultirotorClient` waits up to its `timeout_value` (3600 s by
default, counted by a once-a-second tick) for every answer, and a `Future.join()` on a
move waits forever if the server goes away. Here every call has its own deadline in wall
seconds, and a missing answer or a dropped connection becomes `ConnectionLost`, an RPC
error reported by the server becomes `SimulatorError` with the server's words.

Threads. A msgpack-rpc client runs its own Tornado loop on the calling thread and is not
thread-safe, so each controller thread makes its own `AirSimClient` (through a factory)
and uses it only there. In a thread other than the main one without an asyncio loop the
client makes one, which later clients of that thread share (see NOTES.md: a client in a
thread without one fails, and two clients must not share one loop across threads).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cosysairsim
import msgpackrpc
from msgpackrpc.error import RPCError, TransportError

from verifly.errors import ConnectionLost, SimulatorError

Vec3 = tuple[float, float, float]
DEFAULT_PORT = 41451
EXPIRY_POLL = 0.1  # wall s between looks at a call's `expired` condition
CONNECT_TIMEOUT = 5.0  # wall s the first answer may take: a TCP connect to a cold server
NS = 1_000_000_000  # nanoseconds per second: AirSim's time stamps are integer nanoseconds


def to_ns(seconds: float) -> int:
    """Simulated seconds (a setting) as whole nanoseconds."""
    return round(seconds * NS)


def parse_address(text: str) -> tuple[str, int]:
    """'HOST:PORT', 'HOST' or ':PORT' to (host, port); the AirSim default port is 41451."""
    host, sep, port = text.rpartition(":")
    if not sep:
        return text or "127.0.0.1", DEFAULT_PORT
    try:
        number = int(port)
    except ValueError:
        raise SimulatorError(f"--airsim {text!r}: port {port!r} is not a number") from None
    if not 0 < number < 65536:
        raise SimulatorError(f"--airsim {text!r}: port must be 1..65535")
    return host or "127.0.0.1", number


@dataclass(frozen=True)
class Telemetry:
    """One reading of the vehicle: NED position (m, from its start), velocity, collision.

    `stamp_ns` is the simulator's own clock, `MultirotorState.timestamp`: integer
    nanoseconds (AirSim: since the Unix epoch, scaled by its ClockSpeed; the built-in
    simulator: since it started). Only differences of stamps mean anything.
    """

    stamp_ns: int
    position: Vec3
    velocity: Vec3
    collided: bool
    collision_stamp: int
    collision_object: str

    @property
    def sim_time(self) -> float:
        """The stamp in seconds, for display and the trajectory (never for order)."""
        return self.stamp_ns / NS


def _vec(v: Any) -> Vec3:
    return (float(v.x_val), float(v.y_val), float(v.z_val))


class AirSimClient:
    """One connection to AirSim (or `verifly sim`) with a deadline on every call."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        rpc_timeout: float = 10.0,
        vehicle: str = "",
    ) -> None:
        if threading.current_thread() is not threading.main_thread():
            # One loop per thread, shared by that thread's clients as in the main thread:
            # a second client given a loop of its own silenced the first one (the
            # synchronous twin in a worker thread, e.g. a sweep task, hung on its first
            # loop's next call).
            try:
                asyncio.get_event_loop_policy().get_event_loop()
            except RuntimeError:
                asyncio.set_event_loop(asyncio.new_event_loop())
        self.host, self.port, self.vehicle = host, port, vehicle
        self.rpc_timeout = float(rpc_timeout)
        # timeout_value=0 switches off msgpackrpc's own 1 s-tick time-out; ours rules.
        self._api = cosysairsim.MultirotorClient(ip=host, port=port, timeout_value=0)
        self._rpc: msgpackrpc.Client = self._api.client
        self._closed = False

    # -- plumbing -----------------------------------------------------------------------

    def call(
        self,
        method: str,
        *args: Any,
        timeout: float | None = None,
        expired: Callable[[], bool] | None = None,
    ) -> Any:
        """Call `method` and wait at most `timeout` wall seconds (default `rpc_timeout`).

        `expired`, if given, is asked every `EXPIRY_POLL` wall seconds while waiting; when
        it says True the wait ends as an unanswered call (`ConnectionLost`). A move's
        deadline is in simulated time, so the pilot passes one that reads the mission's
        clock (`timeout` is then infinite: a paused simulator makes a move wait, not fail).
        """
        limit = self.rpc_timeout if timeout is None else float(timeout)
        return self._wait(self._send_async(method, *args), method, limit, expired)

    def _wait(
        self, future: Any, method: str, limit: float, expired: Callable[[], bool] | None
    ) -> Any:
        io = self._rpc._loop._ioloop
        deadline = time.monotonic() + limit
        while not future._set_flag:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ConnectionLost(f"{self._where()}: no answer to {method} within {limit:g} s")
            if expired is not None:
                if expired():
                    raise ConnectionLost(
                        f"{self._where()}: no answer to {method} by its simulated deadline"
                    )
                left = min(left, EXPIRY_POLL)
                if future._set_flag:
                    # `expired` may itself call through this client; the loop it ran can
                    # have taken our answer (and its stop), so do not sit out `left`.
                    break
            handle = io.call_later(left, io.stop)
            try:
                io.start()
            finally:
                io.remove_timeout(handle)
        try:
            return future.get()
        except TransportError as exc:
            raise ConnectionLost(f"{self._where()}: {method}: {exc}") from None
        except RPCError as exc:
            raise SimulatorError(f"{self._where()}: {method}: {exc}") from None

    def _where(self) -> str:
        return f"AirSim at {self.host}:{self.port}"

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):  # closing a broken link must not raise
                self._rpc.close()

    def __enter__(self) -> AirSimClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- connection and control ---------------------------------------------------------

    def ping(self, timeout: float | None = None) -> bool:
        return bool(self.call("ping", timeout=timeout))

    def connect(self) -> bool:
        """The first ping: it may take `CONNECT_TIMEOUT` even when `rpc_timeout` is
        shorter, which bounds replies on a link already up (a loaded host once took over
        0.5 s to open the connection and answer, and the mission never started)."""
        return self.ping(timeout=max(self.rpc_timeout, CONNECT_TIMEOUT))

    def enable_api(self, enabled: bool = True) -> None:
        self.call("enableApiControl", bool(enabled), self.vehicle)

    def arm(self, armed: bool = True) -> None:
        self.call("armDisarm", bool(armed), self.vehicle)

    # -- moves (all wait for completion, up to `timeout` wall seconds) -----------------

    def take_off_holding(self, ned: Vec3, velocity: float) -> None:
        """Lift off by holding `ned` (the start): a move there, in force when this returns.

        AirSim's own take-off climbs 3 m straight up, blind: through whatever stands over
        the start. A position hold lifts SimpleFlight off as well, and the built-in
        simulator counts a landed vehicle's first command as its take-off.
        """
        self.send("moveToPosition", *self.move_to_args(ned, velocity))

    def move_to(
        self,
        ned: Vec3,
        velocity: float,
        timeout: float,
        expired: Callable[[], bool] | None = None,
        taken: Callable[[], None] | None = None,
    ) -> bool:
        """moveToPosition; True when the vehicle arrived, False when preempted or failed.

        `timeout` bounds the wait in wall seconds, `expired` in simulated time (see `call`).
        `taken`, if given, is called once the simulator has taken the move (a `ping` after
        it on this connection answered: a connection's requests are served in order), or
        the send failed; only then may another connection's preempt follow it.
        """
        args = self.move_to_args(ned, velocity)
        if taken is None:
            return bool(self.call("moveToPosition", *args, timeout=timeout, expired=expired))
        try:
            future = self._send_async("moveToPosition", *args)
            self.ping()
        finally:
            taken()
        return bool(self._wait(future, "moveToPosition", float(timeout), expired))

    def send(self, method: str, *args: Any) -> None:
        """Send a command without waiting for it to finish (a stop that preempts a move).

        The cheap `ping` after it on the same connection returns only once the server
        has taken the command (msgpack-rpc serves a connection's requests in order), so
        the command is in force when this returns; its own answer is never awaited.
        """
        self._send_async(method, *args)
        self.ping()

    def _send_async(self, method: str, *args: Any) -> Any:
        """Put a request on the wire; its answer's future (not awaited here)."""
        if self._closed:
            raise ConnectionLost(f"{self._where()}: client already closed")
        try:
            return self._rpc.call_async(method, *args)
        except (TransportError, OSError) as exc:
            raise ConnectionLost(f"{self._where()}: {method}: {exc}") from None

    def move_to_args(self, ned: Vec3, velocity: float) -> tuple[Any, ...]:
        """moveToPosition's arguments as AirSim takes them: no time-out, the drone free
        to move in any direction (MaxDegreeOfFreedom), AirSim's own lookahead."""
        x, y, z = (float(v) for v in ned)
        return (
            x, y, z, float(velocity), 3e38, cosysairsim.DrivetrainType.MaxDegreeOfFreedom,
            cosysairsim.YawMode(), -1, 1, self.vehicle,
        )  # fmt: skip

    def stop_at(self, ned: Vec3, velocity: float) -> None:
        """Preempt the running move with one to `ned` (it brakes to stop there)."""
        self.send("moveToPosition", *self.move_to_args(ned, velocity))

    def brake(self) -> None:
        """Preempt the running move with a hover: brake at once, as hard as allowed."""
        self.send("hover", self.vehicle)

    def hover(self, timeout: float | None = None) -> bool:
        return bool(self.call("hover", self.vehicle, timeout=timeout))

    def cancel(self) -> None:
        """Preempt the running move; the vehicle hovers (AirSim's cancelLastTask)."""
        self.call("cancelLastTask", self.vehicle)

    def land(self, timeout: float) -> bool:
        return bool(self.call("land", 60, self.vehicle, timeout=timeout))

    # -- state --------------------------------------------------------------------------

    def telemetry(self, vehicle: str | None = None) -> Telemetry:
        """This client's vehicle, or another one by name (its position in its own frame)."""
        raw = self.call("getMultirotorState", self.vehicle if vehicle is None else vehicle)
        state = cosysairsim.MultirotorState.from_msgpack(raw)
        k = state.kinematics_estimated
        c = state.collision
        return Telemetry(
            stamp_ns=int(state.timestamp),
            position=_vec(k.position),
            velocity=_vec(k.linear_velocity),
            collided=bool(c.has_collided),
            collision_stamp=int(c.time_stamp),
            collision_object=str(c.object_name),
        )

    # -- scene --------------------------------------------------------------------------

    def list_objects(self, pattern: str) -> list[str]:
        return [str(n) for n in self.call("simListSceneObjects", pattern)]

    def object_box(self, name: str, retries: int = 2) -> tuple[Vec3, Vec3] | None:
        """(centre NED m, scale) of a scene object; None if AirSim keeps answering NaN."""
        for _ in range(retries + 1):
            pose = cosysairsim.Pose.from_msgpack(self.call("simGetObjectPose", name, True))
            scale = cosysairsim.Vector3r.from_msgpack(self.call("simGetObjectScale", name))
            centre, size = _vec(pose.position), _vec(scale)
            if all(math.isfinite(v) for v in (*centre, *size)):
                return centre, size
        return None

    def create_voxel_grid(
        self, centre: Vec3, size: tuple[int, int, int], res: float, path: str
    ) -> bool:
        position = cosysairsim.Vector3r(*centre)
        return bool(
            self.call("simCreateVoxelGrid", position, *size, float(res), path, timeout=60.0)
        )


ClientFactory = Callable[[], AirSimClient]


def client_factory(host: str, port: int, *, rpc_timeout: float = 10.0) -> ClientFactory:
    """A factory each controller thread calls to get its own connection."""

    def make() -> AirSimClient:
        return AirSimClient(host, port, rpc_timeout=rpc_timeout)

    return make
