"""One Storm child-process runner: spawn, time-out, kill, answer, memory errors.

Why a child. stormpy runs Storm in-process and offers no way to interrupt it, so every
Storm call that must keep a time-out (`StormEngine.solve`, `StormPolicyEngine.solve_policy`,
the cross-check's sound and exact values) runs here: `run_in_child(work, *args)` calls
`work(*args, progress=...)` in a child forked from a `forkserver` that has stormpy
preloaded (a fork costs milliseconds, and forking a clean server process is safe even
when the caller runs threads), and waits at most `timeout` seconds for the answer.

What the parent is told, and when:

* `progress(name)` in the child sends `("phase", name)`; past the time-out the child is
  killed and `EngineTimeout` names the phase it was in;
* the answer (plain data: it crosses the pipe pickled) comes back as the return value;
* an `EngineError` in the child is re-raised with its message; any other exception is
  "Storm failed: ..." (a `MemoryError` is said to be one: "Storm ran out of memory");
* a child that dies without answering (the kernel's OOM killer sends SIGKILL) is an
  `EngineError` with its exit code;
* Ctrl-C (it reaches the whole process group) comes back as `KeyboardInterrupt`, so the
  command stops as for Ctrl-C (exit 130) rather than calling it Storm's failure.

On every way out of `run_in_child` (answer, error, time-out, the parent's own Ctrl-C or
SIGTERM raised as `KeyboardInterrupt` by `cli.signals`) the child is killed and joined.
`work` must be a module-level function (it is pickled by reference).
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from typing import TypeVar

from verifly.errors import EngineError, EngineTimeout

T = TypeVar("T")
Progress = Callable[[str], None]


def answer(conn: Connection, work: Callable[[], object]) -> None:
    """In the child: run `work` and send its answer to `run_in_child`.

    A `SystemExit` ends the child, which the parent reports with its exit code.
    """
    # Storm prints its errors (and log lines) on stdout/stderr as well; the message
    # travels in the exception, and nothing breaks the parent's `--json` output.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    try:
        # SIGINT comes blocked from the forkserver (see `_sigint_blocked`); one that
        # arrived meanwhile is raised here, inside the try.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        conn.send(("ok", work()))
    except EngineError as exc:
        conn.send(("error", str(exc)))
    except KeyboardInterrupt:
        conn.send(("interrupted", "Storm's process was interrupted"))
    except MemoryError:
        conn.send(("error", "Storm ran out of memory (MemoryError in its process)"))
    except Exception as exc:  # anything else is still Storm's failure
        conn.send(("error", f"Storm failed: {type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def _worker(
    conn: Connection,
    work: Callable[..., object],
    args: tuple[object, ...],
    kwargs: dict[str, object],
) -> None:
    answer(conn, lambda: work(*args, progress=lambda p: conn.send(("phase", p)), **kwargs))


@functools.cache
def _context() -> multiprocessing.context.ForkServerContext:
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(
        ["stormpy", "verifly.engines.storm.child", "verifly.engines.storm.engine"]
    )
    return ctx


_MAIN_LOCK = threading.Lock()


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Start processes with SIGINT blocked (the mask is inherited across exec).

    A terminal's Ctrl-C goes to the whole process group: without this, the forkserver
    and resource tracker, still importing when it comes, print KeyboardInterrupt
    tracebacks over the command's one line. Blocked, not ignored: a Ctrl-C meant for
    this process meanwhile stays pending and arrives when the block ends. The resource
    tracker is started first, on its own: starting it unblocks SIGINT again.
    """
    from multiprocessing import forkserver, resource_tracker

    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        resource_tracker.ensure_running()
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        forkserver.ensure_running()
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def _main_hidden() -> Iterator[None]:
    """Start children without re-running the caller's main script in them.

    multiprocessing makes a forkserver child re-import `__main__` (by path or module
    name), which breaks scripts without an `if __name__ == "__main__"` guard. The child
    only runs `_worker` from this module, so while the process starts (the parent reads
    `__main__` synchronously in `start()`) `__main__` shows neither file nor spec.
    """
    main = sys.modules.get("__main__")
    if main is None:
        yield
        return
    with _MAIN_LOCK:
        saved: dict[str, object] = {
            k: main.__dict__[k] for k in ("__file__", "__spec__") if k in main.__dict__
        }
        main.__dict__.pop("__file__", None)
        main.__dict__["__spec__"] = None
        try:
            yield
        finally:
            main.__dict__.pop("__spec__", None)
            main.__dict__.update(saved)


def run_in_child(
    work: Callable[..., T],
    *args: object,
    on: str,
    timeout: float,
    **kwargs: object,
) -> T:
    """`work(*args, progress=..., **kwargs)` in a forkserver child; its answer, or why not.

    `on` names what is solved (the model file) in the messages. See the module doc.
    """
    ctx = _context()
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_worker, args=(child, work, args, kwargs), daemon=True)
    with _main_hidden(), _sigint_blocked():
        proc.start()
    child.close()
    deadline = time.monotonic() + timeout
    phase = "start"
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not parent.poll(left):
                raise EngineTimeout(
                    f"Storm gave no answer within the {timeout:g} s time-out "
                    f"(stopped during {phase}) on {on}"
                )
            try:
                kind, payload = parent.recv()
            except EOFError:
                proc.join(1.0)
                killed = (
                    "; killed by SIGKILL, e.g. by the kernel when memory ran out"
                    if proc.exitcode == -signal.SIGKILL
                    else ""
                )
                raise EngineError(
                    f"Storm's process ended without an answer (exit code {proc.exitcode}, "
                    f"during {phase}{killed}) on {on}"
                ) from None
            if kind == "phase":
                phase = payload
            elif kind == "ok":
                return payload
            elif kind == "interrupted":
                raise KeyboardInterrupt(payload)
            else:
                raise EngineError(payload)
    finally:
        parent.close()
        if proc.is_alive():
            proc.kill()
        proc.join(5.0)


def run_storm(
    work: Callable[..., T],
    *args: object,
    isolate: bool,
    on: str,
    timeout: float,
    **kwargs: object,
) -> T:
    """`run_in_child` when `isolate`, else `work` in this process (for debugging).

    In this process the time-out is only checked after the call, and the error says so.
    """
    if isolate:
        return run_in_child(work, *args, on=on, timeout=timeout, **kwargs)
    t0 = time.perf_counter()
    out = work(*args, **kwargs)
    if time.perf_counter() - t0 > timeout:
        raise EngineTimeout(
            f"Storm took {time.perf_counter() - t0:.1f} s, over the {timeout:g} s time-out "
            f"(in-process: the time-out is only checked after the solve) on {on}"
        )
    return out
