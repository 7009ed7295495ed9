"""`Simulator`: the AirSim-compatible msgpack-rpc server around a `SimWorld`.

Threading model. One background thread owns an asyncio loop and a Tornado IOLoop on it
(its own, never the caller's: a client in the same process runs its own loop, see
NOTES.md). On that thread run the RPC handlers and a periodic tick (every `tick` wall
seconds) that advances the world by the physics steps the wall clock owes at
`clock_speed`, at most `CHUNK_TICKS` ticks' worth at a time, serving the requests that
came in between chunks (a late thread catches up without running ahead of its API). So
all simulation state changes on one thread; `SimWorld.lock` is still taken by the tick
and by every request, so that other threads (tests, the controller) can read state
through `Simulator.state()` and friends consistently. Moves answer through
`msgpackrpc.server.AsyncResult` when the tick finishes them, so the server keeps serving
meanwhile. `stop()` aborts running moves (their callers get False), closes the sockets and
joins the thread with a time-out.

Hardening. Requests are dispatched through an explicit table of AirSim names (never
`getattr` on the request), wrong argument counts and handler errors come back as RPC
errors in rpclib's words, and bytes that are not msgpack-rpc close only that connection.
The listening socket is bound by us (the library would bind every interface) to
127.0.0.1 unless `allow_remote` is set: the AirSim API has no authentication.

One module though over 400 lines: the msgpack-rpc transport (its size cap, loopback
binding, connection handling) and the `Simulator` that owns the clock, the physics
thread and the faults are started, served and ended together, in one lifecycle.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import ipaddress
import logging
import socket
import threading
import time
import types
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import msgpackrpc
import tornado.ioloop
import tornado.netutil
import tornado.tcpserver
from msgpackrpc import message as rpc_message
from msgpackrpc.transport import tcp as rpc_tcp
from tornado.iostream import IOStream

from verifly.sim.api import API_METHODS, AirSimApi
from verifly.sim.clock import Pacer
from verifly.sim.errors import SimulatorError
from verifly.sim.faults import Faults, FaultyResponder, Responder
from verifly.sim.physics import SimWorld
from verifly.sim.scene import Scene, SceneBox, SimConfig, Vec3
from verifly.sim.trajectory import TrajectoryRecorder, TrajectorySample
from verifly.sim.vehicle import Collision

log = logging.getLogger("verifly.sim")

CHUNK_TICKS = 2  # a paced tick runs at most this many ticks of nominal simulated time

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 41451
# The largest request a client may send. AirSim's requests are small (names, poses, a
# voxel grid's size); the big payloads (images) travel from the server to the client.
MAX_REQUEST_BYTES = 16 * 1024 * 1024
TRAJECTORY_FILE = "trajectory.jsonl"
# Polled state queries are logged at debug level only; commands at info level.
_QUIET = frozenset(
    {
        "ping",
        "getMultirotorState",
        "simGetVehiclePose",
        "simGetCollisionInfo",
        "simGetObjectPose",
        "simGetObjectScale",
        "simListSceneObjects",
        "simIsPaused",
        "simIsPause",
        "isApiControlEnabled",
        "simGetGroundTruthKinematics",
        "getServerVersion",
        "getMinRequiredClientVersion",
    }
)


def is_loopback(host: str) -> bool:
    """True for 'localhost' and loopback IP literals; names are not resolved."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Connection(rpc_tcp.ServerSocket):
    """A client connection that survives bad input instead of dying silently."""

    def __init__(self, stream: IOStream, transport: _Listener, peer: str) -> None:
        self._peer = peer
        super().__init__(stream, transport)
        # The library's unpacker would buffer up to msgpack's default (100 MiB) and then
        # raise BufferFull out of the read loop, killing the handler with the socket open.
        self._unpacker = msgpack.Unpacker(max_buffer_size=MAX_REQUEST_BYTES)

    async def on_read(self, data: bytes) -> None:
        if not data:
            return
        try:
            self._unpacker.feed(data)
        except msgpack.BufferFull:
            log.warning(
                "closing connection from %s: a request of more than %d MiB",
                self._peer,
                MAX_REQUEST_BYTES >> 20,
            )
            self.close()
            return
        while True:
            try:
                msg = next(self._unpacker)
            except StopIteration:
                return
            except Exception as exc:  # not msgpack: the stream cannot be resynchronised
                log.warning("closing connection from %s: undecodable bytes (%s)", self._peer, exc)
                self.close()
                return
            await self.on_message(msg)

    async def on_message(self, msg: object) -> None:
        server = self._transport._server
        if isinstance(msg, list) and len(msg) == 4 and msg[0] == rpc_message.REQUEST:
            await server.on_request(self, msg[1], msg[2], msg[3])
        elif isinstance(msg, list) and len(msg) == 3 and msg[0] == rpc_message.NOTIFY:
            await server.on_notify(msg[1], msg[2])
        elif isinstance(msg, list) and len(msg) >= 2 and isinstance(msg[1], int):
            await self.send_message(
                [rpc_message.RESPONSE, msg[1], "rpclib: invalid msgpack-rpc message", None]
            )
        else:
            log.warning("closing connection from %s: not a msgpack-rpc message", self._peer)
            self.close()


class _TCPServer(tornado.tcpserver.TCPServer):
    def __init__(self, transport: _Listener) -> None:
        super().__init__()
        self._transport = transport

    def handle_stream(self, stream: IOStream, address: object) -> None:
        peer = f"{address[0]}:{address[1]}" if isinstance(address, tuple) else str(address)
        faults = self._transport.faults
        if faults is not None and faults.refusing():
            log.info("refusing connection from %s (fault injection)", peer)
            stream.close()
            return
        log.info("client connected from %s", peer)
        self._transport.streams.add(stream)

        def closed() -> None:
            self._transport.streams.discard(stream)
            log.info("client %s disconnected", peer)

        stream.set_close_callback(closed)
        _Connection(stream, self._transport, peer)


class _Listener:
    """msgpackrpc's transport interface over sockets we bound ourselves."""

    def __init__(self, sockets: list[socket.socket], faults: Faults | None = None) -> None:
        self._sockets = sockets
        self._server: msgpackrpc.Server = None  # set by `listen`
        self._tcp: _TCPServer | None = None
        self.streams: set[IOStream] = set()
        self.faults = faults

    def listen(self, server: msgpackrpc.Server) -> None:
        self._server = server
        self._tcp = _TCPServer(self)
        self._tcp.add_sockets(self._sockets)

    def close(self) -> None:
        if self._tcp is not None:
            self._tcp.stop()
        self.drop_streams()

    def drop_streams(self) -> int:
        """Close every client connection (the listening socket stays); how many."""
        streams = list(self.streams)
        for s in streams:
            s.close()
        return len(streams)


class _RpcServer(msgpackrpc.Server):
    """msgpackrpc.Server with table dispatch and rpclib-worded errors."""

    def __init__(
        self,
        table: dict[str, Callable[..., object]],
        lock: threading.RLock,
        loop: msgpackrpc.Loop,
        builder: types.SimpleNamespace,
        faults: Faults | None = None,
        now: Callable[[], float] | None = None,
    ):
        super().__init__(None, loop=loop, builder=builder)
        self._table = table
        self._signatures = {n: inspect.signature(f) for n, f in table.items()}
        self._lock = lock
        self._faults = faults
        self._now = now

    async def dispatch(self, method: Any, param: Any, responder: Responder) -> None:
        if self._faults is not None and self._now is not None:
            with self._lock:
                verdict = self._faults.on_request(self._now())
            if verdict != (False, 0.0):
                responder = FaultyResponder(responder, verdict, asyncio.sleep)
        try:
            name = method.decode("utf-8", "replace") if isinstance(method, bytes) else method
            nargs = len(param) if isinstance(param, list | tuple) else 0
            fn = self._table.get(name) if isinstance(name, str) else None
            if fn is None:
                raise _RpcError(
                    f"rpclib: server could not find function '{name}' with argument count {nargs}."
                )
            if not isinstance(param, list | tuple):
                raise _RpcError(f"rpclib: function '{name}' called with non-array arguments.")
            try:
                self._signatures[name].bind(*param)
            except TypeError as exc:
                raise _RpcError(
                    f"Function '{name}' was called with an invalid number of arguments "
                    f"({nargs}): {exc}"
                ) from None
            (log.debug if name in _QUIET else log.info)("rpc %s%s", name, _short(param))
            with self._lock:
                result = fn(*param)
            if isinstance(result, msgpackrpc.server.AsyncResult):
                await result.set_responder(responder)
            else:
                await responder.set_result(result)
        except Exception as exc:
            if isinstance(exc, _RpcError):
                text = str(exc)
            else:
                text = (
                    f"rpclib: function '{method}' (called with {len(param) if isinstance(param, list) else 0}"
                    f" arg(s)) threw an exception. The exception contained this information: {exc}."
                )
            log.info("rpc error: %s", text)
            try:
                await responder.set_error(text)
            except Exception:  # the client went away
                log.debug("could not send error", exc_info=True)


class _RpcError(Exception):
    pass


def _short(param: object) -> str:
    text = repr(tuple(param)) if isinstance(param, list | tuple) else repr(param)
    return text if len(text) <= 200 else text[:197] + "..."


@dataclass(frozen=True)
class VehicleState:
    """A consistent snapshot of one vehicle (its API frame: NED m from its start)."""

    name: str
    time: float
    position: Vec3
    velocity: Vec3
    landed: bool
    api_enabled: bool
    moving_command: bool
    collision: Collision | None


class _Ticker:
    """The physics on the simulator's IO loop: paced ticks, or un-paced lockstep.

    Paced, each tick steps the world by the simulated time the `Pacer` says is due at
    `clock_speed`; un-paced, a running command is flown as fast as the CPU allows.
    """

    def __init__(self, sim: Simulator, world: SimWorld, io: tornado.ioloop.IOLoop) -> None:
        self.sim = sim
        self.world = world
        self.io = io
        self.pacer = Pacer(world.config.clock_speed, world.clock.step)
        self.last_flush = time.monotonic()

    def busy(self) -> bool:
        """Some vehicle runs a command other than a take-off.

        A take-off is not waited for (the controller supersedes it with its first move at
        once), so it runs paced like idle time: flown un-paced, it would climb its full
        3 m before that move arrived.
        """
        commands = self.sim._commands
        return any(
            v.command is not None and commands.get(v.name) != "takeoff"
            for v in self.world.vehicles.values()
        )

    def tick(self) -> None:
        """One tick: the simulated time due, or (un-paced and busy) the running command."""
        world = self.world
        if self.sim.unpaced and not world.clock.paused and self.busy():
            self.run_unpaced()
            return
        with world.lock:
            again = self._paced()
        if again:
            self.io.add_callback(self.tick)  # serve what came in, then the next chunk

    def _paced(self) -> bool:
        """Step the world by what is due, at most a chunk; whether a backlog is left."""
        world, pacer, faults = self.world, self.pacer, self.sim.faults
        pacer.clock_speed = world.config.clock_speed * faults.sim_speed
        due = pacer.due()
        if world.clock.paused:
            pacer.hold()
            return False
        n = world.clock.allowed(due)
        if n < due:
            pacer.hold()
        # Behind (a starved thread): the backlog runs in chunks of two ticks' nominal
        # time, with the requests that came meanwhile served between them, as AirSim
        # serves its API beside its physics. In one batch, a stop sent meanwhile would wait
        # for the whole backlog: seconds of simulated flight, enough to reach the wall it
        # was meant to avoid.
        chunk = max(1, int(CHUNK_TICKS * self.sim._tick * pacer.clock_speed / pacer.step))
        again = n > chunk
        if again:
            pacer.refund(n - chunk)
            n = chunk
        limit = time.perf_counter() + 0.05
        done_before = world.completions
        for i in range(n):
            world.step()
            if world.completions != done_before:
                # A command finished: reply at this simulated instant, so the client's
                # next command is not late by the rest of the batch.
                pacer.refund(n - i - 1)
                break
            if (i & 63) == 63 and time.perf_counter() > limit:
                pacer.hold()  # falling behind: run slower than asked
                break
        faults.watchdog(world)
        now = time.monotonic()
        if now - self.last_flush > 0.5:
            world.recorder.flush()
            self.last_flush = now
        return again

    def run_unpaced(self) -> None:
        """Lockstep: fly the running command to its end, answered at that instant.

        The controller's next request finds the clock where the move left it.
        """
        world = self.world
        with world.lock:
            limit = time.perf_counter() + 0.05
            done_before = world.completions
            n = world.clock.allowed(1 << 30)
            for i in range(n):
                world.step()
                if world.completions != done_before or not self.busy():
                    break
                if (i & 63) == 63 and time.perf_counter() > limit:
                    self.io.add_callback(self.tick)  # serve requests, then carry on
                    break
            self.pacer.hold()  # the wall time spent here is not owed to idle time
            self.sim.faults.watchdog(world)


class Simulator:
    """verifly's built-in AirSim: `with Simulator(scene, port=0) as sim: ... sim.port`.

    `port=0` picks a free port (read it from `sim.port`). `clock_speed` overrides the
    scene's. With `out_dir`, the trajectory goes to `out_dir/trajectory.jsonl` and relative
    voxel-grid file names resolve there. A host other than loopback needs
    `allow_remote=True` (and remote clients may then write voxel grids only in `out_dir`).
    `unpaced=True` (the sweep's lockstep): while any vehicle runs a command the world is
    stepped as fast as the CPU allows and the command answers at the simulated instant
    it ends; with no command running, time passes at `clock_speed` as usual (hovers and
    timed waits still come). A flown command then does not depend on the wall clock; the
    idle time between commands does.
    """

    def __init__(
        self,
        scene: Scene,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        unpaced: bool = False,
        clock_speed: float | None = None,
        out_dir: str | Path | None = None,
        allow_remote: bool = False,
        tick: float = 0.005,
        keep_samples: bool = True,
        voxel_anywhere: bool = False,
    ) -> None:
        if not is_loopback(host) and not allow_remote:
            raise SimulatorError(
                f"refusing to bind {host}: the AirSim API has no authentication; "
                "pass allow_remote (--allow-remote) to serve beyond this machine"
            )
        if clock_speed is not None:
            scene = Scene(
                boxes=scene.boxes,
                vehicles=scene.vehicles,
                events=scene.events,
                config=_with_speed(scene.config, clock_speed),
                unreal_origin_cm=scene.unreal_origin_cm,
            )
        self.scene = scene
        self.host = host
        self._requested_port = port
        self.port = port
        self.allow_remote = allow_remote
        self.voxel_anywhere = voxel_anywhere
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.trajectory_path = self.out_dir / TRAJECTORY_FILE if self.out_dir else None
        self._tick = tick
        self._keep = keep_samples
        self.world: SimWorld | None = None
        self._thread: threading.Thread | None = None
        self._io: tornado.ioloop.IOLoop | None = None
        self._ready = threading.Event()
        self._stopped = threading.Event()
        self._failure: BaseException | None = None
        self._listener: _Listener | None = None
        self.faults = Faults()  # fault injection (see verifly.sim.faults); all off
        self.unpaced = unpaced
        self._kick: Callable[[], None] | None = None  # run a tick now (set by the thread)
        self._commands: dict[str, str] = {}  # vehicle -> its latest command's name

    # -- lifecycle ----------------------------------------------------------------------

    def start(self, timeout: float = 10.0) -> Simulator:
        """Bind, start the server thread and wait until it serves."""
        if self._thread is not None:
            raise SimulatorError("simulator already started")
        try:
            sockets = tornado.netutil.bind_sockets(
                self._requested_port, address=self.host, family=socket.AF_INET
            )
        except OSError as exc:
            raise SimulatorError(
                f"cannot listen on {self.host}:{self._requested_port}: {exc}"
            ) from exc
        self.port = sockets[0].getsockname()[1]
        if not is_loopback(self.host):
            log.warning(
                "serving the AirSim API on %s:%d: anyone who can reach it can fly the vehicles",
                self.host,
                self.port,
            )
        if self.world is None:  # a restart keeps the world it had
            recorder = TrajectoryRecorder(self.trajectory_path, keep=self._keep)
            self.world = SimWorld(self.scene, recorder)
            self.world.listeners.append(self._on_note)
        self._thread = threading.Thread(
            target=self._run, args=(sockets,), name=f"verifly-sim:{self.port}", daemon=True
        )
        self._thread.start()
        if not self._ready.wait(timeout):
            raise SimulatorError("simulator thread did not start in time")
        if self._failure is not None:
            raise SimulatorError(f"simulator failed to start: {self._failure}")
        log.info(
            "simulator serving on %s:%d (clock speed %g, vehicles %s)",
            self.host,
            self.port,
            self.scene.config.clock_speed,
            ", ".join(self.world.vehicles),
        )
        return self

    def _run(self, sockets: list[socket.socket]) -> None:
        """The simulator's thread: its own IO loop serving the API and stepping physics."""
        try:
            asyncio.set_event_loop(asyncio.new_event_loop())
            io = tornado.ioloop.IOLoop()
            self._io = io
            world = self.world
            assert world is not None
            server = self._rpc_server(world, io, sockets)
            ticker = _Ticker(self, world, io)
            self._kick = lambda: io.add_callback(ticker.tick)
            io.add_callback(lambda: self._listen(server, ticker))
            io.start()
            io.close(all_fds=True)
        except BaseException as exc:  # reported to start()
            self._failure = exc
            log.exception("simulator thread failed")
            self._ready.set()
        finally:
            self._stopped.set()

    def _rpc_server(
        self, world: SimWorld, io: tornado.ioloop.IOLoop, sockets: list[socket.socket]
    ) -> _RpcServer:
        """The msgpack-rpc server of `API_METHODS` on the bound `sockets`."""
        api = AirSimApi(
            world,
            self._schedule,
            voxel_dir=self.out_dir,
            voxel_anywhere=self.voxel_anywhere,
        )
        table = {n: getattr(api, n) for n in API_METHODS}
        self._listener = _Listener(sockets, self.faults)
        builder = types.SimpleNamespace(ServerTransport=lambda address: self._listener)
        return _RpcServer(
            table,
            world.lock,
            msgpackrpc.Loop(io),
            builder,
            faults=self.faults,
            now=lambda: world.clock.now,
        )

    def _listen(self, server: _RpcServer, ticker: _Ticker) -> None:
        """On the IO loop: accept clients, start the ticks, then tell `start` it is up."""
        io = ticker.io
        server.listen(msgpackrpc.Address(self.host, self.port))
        self._periodic = tornado.ioloop.PeriodicCallback(ticker.tick, self._tick * 1000.0)
        self._periodic.start()
        listener = self._listener
        assert listener is not None
        self.faults._schedule = io.add_callback
        self.faults._close_streams = listener.drop_streams
        self._ready.set()

    def _on_note(self, kind: str, data: dict) -> None:
        """Un-paced: a new command starts flying at once, not at the next tick."""
        kick = self._kick
        if kind == "command":
            self._commands[str(data.get("vehicle"))] = str(data.get("command"))
        if self.unpaced and kind == "command" and kick is not None:
            with contextlib.suppress(RuntimeError):  # the loop is closing
                kick()

    def _schedule(self, fn: Callable[..., object], *args: object) -> None:
        """Run `fn(*args)` (may be a coroutine function) on the server loop; thread-safe."""
        io = self._io
        if io is None or self._stopped.is_set():
            return

        async def safely() -> None:
            try:
                out = fn(*args)
                if inspect.isawaitable(out):
                    await out
            except Exception:  # e.g. the client closed its connection meanwhile
                log.debug("deferred reply failed", exc_info=True)

        io.add_callback(safely)

    def stop(self, timeout: float = 5.0, *, _keep_world: bool = False) -> None:
        """Abort running moves, close connections, stop and join the thread."""
        self.faults._schedule = self.faults._close_streams = None
        thread, io, world = self._thread, self._io, self.world
        if thread is None:
            return
        if io is not None and not self._stopped.is_set():

            async def shutdown() -> None:
                periodic = getattr(self, "_periodic", None)
                if periodic is not None:
                    periodic.stop()
                if world is not None:
                    with world.lock:
                        for v in world.vehicles.values():
                            if v.command is not None:
                                v.command.finish(False)
                                v.command = None
                await asyncio.sleep(0.05)  # let those replies go out
                if self._listener is not None:
                    self._listener.close()
                io.stop()

            with contextlib.suppress(RuntimeError):  # loop already closed
                io.add_callback(shutdown)
        thread.join(timeout)
        if thread.is_alive():
            log.warning("simulator thread did not stop within %.1f s", timeout)
        if world is not None and not _keep_world:
            world.recorder.close()
        self._thread = None
        log.info("simulator on port %d stopped", self.port)

    def restart(self, down_for: float = 0.0, timeout: float = 10.0) -> Simulator:
        """Kill the server and start it again on the same port, keeping the world.

        Like a crashed and relaunched server: every connection and running move is lost
        (callers of a move get False), the vehicles keep where they are. `down_for` wall
        seconds pass with nothing listening.
        """
        if self._thread is None:
            raise SimulatorError("simulator not started")
        self.stop(timeout, _keep_world=True)
        if down_for > 0:
            time.sleep(down_for)
        self._requested_port = self.port
        self._ready.clear()
        self._stopped.clear()
        self._failure = None
        return self.start(timeout)

    def __enter__(self) -> Simulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and not self._stopped.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the server thread ends (or `timeout`); True if it ended."""
        return self._stopped.wait(timeout)

    # -- in-process views ---------------------------------------------------------------

    def _w(self) -> SimWorld:
        if self.world is None:
            raise SimulatorError("simulator not started")
        return self.world

    @property
    def time(self) -> float:
        """Simulated seconds since start."""
        w = self._w()
        with w.lock:
            return w.clock.now

    def state(self, vehicle: str = "") -> VehicleState:
        w = self._w()
        with w.lock:
            v = w.vehicle(vehicle)
            return VehicleState(
                name=v.name,
                time=w.clock.now,
                position=v.local(v.pos),
                velocity=v.vel,
                landed=v.landed,
                api_enabled=v.api_enabled,
                moving_command=v.command is not None,
                collision=v.collision,
            )

    def trajectory(self, vehicle: str = "") -> list[TrajectorySample]:
        """Samples recorded so far for `vehicle` (kept in memory unless keep_samples=False)."""
        w = self._w()
        with w.lock:
            name = w.vehicle(vehicle).name
            return list(w.recorder.samples.get(name, []))

    def events(self, kind: str | None = None) -> list[dict[str, object]]:
        """Recorded happenings (`command`, `done` with `ok` and `took`, `collision`,
        `scene`), as in the trajectory file; optionally only one kind."""
        w = self._w()
        with w.lock:
            return [dict(e) for e in w.recorder.events if kind is None or e["event"] == kind]

    def objects(self) -> list[SceneBox]:
        w = self._w()
        with w.lock:
            return w.objects.boxes()

    def wait_for_time(self, sim_seconds: float, timeout: float = 10.0) -> bool:
        """Wait (wall `timeout`) until simulated time reaches `sim_seconds`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.time >= sim_seconds:
                return True
            time.sleep(0.002)
        return self.time >= sim_seconds


def _with_speed(config: SimConfig, clock_speed: float) -> SimConfig:
    return SimConfig(
        clock_speed=clock_speed,
        physics_step=config.physics_step,
        vehicle=config.vehicle,
        wind=config.wind,
        record_interval=config.record_interval,
    )
