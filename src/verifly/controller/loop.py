"""The mission loop's contract (the seed's main threads), shared by the watcher, checker and pilot.

Each loop is an object with `ready()` (is there something to do? read under the state's
lock), `act()` (do one round of work: RPCs and model checking happen here, without the
lock) and `run()`, the thread body: wait on the condition until `ready()` or stop, act,
repeat. The same `ready()`/`act()` pairs are driven round-robin on one thread by
`sync.run_sync`, the synchronous twin (STYLE.md #7), so the threaded controller and a
step-by-step run share every line of mission logic. A round that raises is handed to
the failsafe (`failsafe.Failsafe.handle`) or stops the mission with its reason.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from verifly.controller.context import MissionContext
from verifly.controller.state import MissionState
from verifly.errors import (
    CollisionError,
    EngineError,
    SimulatorError,
    UnreachableGoal,
    VeriflyError,
)
from verifly.simclient import AirSimClient, Telemetry

log = logging.getLogger("verifly.controller")


def reason_for(exc: BaseException) -> str:
    """The stop reason an error means."""
    if isinstance(exc, CollisionError):
        return "collision"
    if isinstance(exc, UnreachableGoal):
        return "unreachable"
    if isinstance(exc, EngineError):
        return "engine"
    if isinstance(exc, SimulatorError):
        return "connection"
    return "error"


def check_collision(state: MissionState, tel: Telemetry, baseline: int) -> None:
    """Stop the mission if the vehicle reports a collision newer than the baseline."""
    if tel.collided and tel.collision_stamp != baseline:
        state.emit("collision", object=tel.collision_object, position=list(tel.position))
        state.stop(
            "collision",
            f"collided with {tel.collision_object or 'an object'} at "
            f"({tel.position[0]:.2f}, {tel.position[1]:.2f}, {tel.position[2]:.2f}) NED",
        )


class Loop:
    """A mission loop: `ready()` under the lock, `act()` without it, `run()` as a thread."""

    name = "loop"

    def __init__(self, ctx: MissionContext) -> None:
        self.ctx = ctx
        self.state = ctx.state
        self.client: AirSimClient | None = None

    def ready(self) -> bool:  # called with the lock held
        raise NotImplementedError

    def act(self) -> None:
        raise NotImplementedError

    def setup(self) -> None:
        """Once, on the loop's own thread, before the first round."""

    def wait_timeout(self) -> float:
        """How long to wait for `ready()` before `idle()` runs (wall seconds)."""
        return 1.0

    def idle(self) -> None:
        """Runs when a wait timed out without work (with the lock held)."""

    def reconnected(self) -> None:
        """The failsafe restored this loop's link (its own thread), before it acts again."""

    def guarded(self, fn: Callable[[], None]) -> bool:
        """Run fn; a failure stops the mission with its reason. False if it failed."""
        fs = self.ctx.failsafe if fn in (self.act, self.setup) else None
        try:
            if fs is not None and fn == self.act:
                fs.before_act(self)
            fn()
            if fs is not None and fn == self.act:
                fs.after_act(self)
            return True
        except VeriflyError as exc:
            if fs is not None and fs.handle(self, exc):
                # A failsafe took it (hold, reconnect, retry); a set-up runs again.
                return True if fn == self.act else self.guarded(fn)
            self.state.stop(reason_for(exc), f"{self.name}: {exc}")
        except Exception as exc:  # a bug must still end the mission cleanly
            log.exception("%s failed", self.name)
            self.state.stop("error", f"{self.name}: {type(exc).__name__}: {exc}")
        return False

    def run(self) -> None:
        """The thread body: its own client, then wait/act until the mission stops."""
        state = self.state
        try:
            if not self.guarded(self._connect) or not self.guarded(self.setup):
                return
            while True:
                with state.cond:
                    state.cond.wait_for(
                        lambda: state.stopped or self.ready(), timeout=self.wait_timeout()
                    )
                    if state.stopped:
                        return
                    if not self.ready():
                        self.idle()
                        continue
                if not self.guarded(self.act):
                    return
        finally:
            if self.client is not None:
                self.client.close()

    def _connect(self) -> None:
        self.client = self.ctx.factory()
