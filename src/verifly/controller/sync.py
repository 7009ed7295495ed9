"""`run_sync`: the synchronous twin of the threaded controller (STYLE.md #7).

The same loops' `ready()`/`act()` rounds in turn on the calling thread, so a
step-by-step run (`verifly fly --sync`, sweeps) and the threaded one share every line of
mission logic and can be compared on the same scenario.
"""

from __future__ import annotations

from collections.abc import Callable

from verifly.controller.loop import Loop
from verifly.controller.state import MissionState


def run_sync(loops: list[Loop], state: MissionState, on_round: Callable[[], None]) -> None:
    """The synchronous twin: the loops' rounds in turn on this thread, one client each."""
    try:
        for loop in loops:
            if not loop.guarded(loop._connect) or not loop.guarded(loop.setup):
                return
        while not state.stopped:
            for loop in loops:
                with state.cond:
                    if state.stopped:
                        return
                    go = loop.ready()
                    if not go:
                        loop.idle()
                if go and not loop.guarded(loop.act):
                    return
            on_round()
            with state.cond:  # nothing to do this round: wait for the next poll
                if not any(lp.ready() for lp in loops) and not state.stopped:
                    state.cond.wait(timeout=min(lp.wait_timeout() for lp in loops))
    finally:
        for loop in loops:
            if loop.client is not None:
                loop.client.close()
