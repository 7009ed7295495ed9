"""Stop signals: SIGINT, SIGTERM and SIGHUP all mean Ctrl-C, and it is raised once.

Why one path: `fly` has a careful way to stop (hover, release control, write the
report) that runs when `KeyboardInterrupt` reaches the mission; a SIGTERM from a service
manager or a SIGHUP from a closed terminal deserves the same, instead of the default
death with a vehicle still under API control. `plan` likewise must kill its Storm child
on its way out, which happens in a `finally` only if the signal is turned into an
exception.

Why once: the code that runs after the first interrupt (the shutdown, the report) must
not itself be interrupted, or the report is lost; so later signals are only counted.
A command may also say that the work has reached its end (`defer_while`): a first
signal then is counted, not raised, and the command finishes and exits 130.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopSignals:
    """Installs the handler (main thread only) and remembers what arrived."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self._deferring: Callable[[], bool] = lambda: False
        self._previous: dict[int, Any] = {}

    def install(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def defer_while(self, predicate: Callable[[], bool]) -> None:
        """While `predicate()` is true a first signal is counted, not raised."""
        self._deferring = predicate

    @property
    def name(self) -> str | None:
        """The first signal's name (SIGINT, SIGTERM, ...), or None."""
        return signal.Signals(self.received[0]).name if self.received else None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.received.append(signum)
        if len(self.received) == 1 and not self._deferring():
            raise KeyboardInterrupt(signal.Signals(signum).name)
