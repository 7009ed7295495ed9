"""The sweep on Dask distributed: connect or start a cluster, submit, collect rows.

By default an embedded `LocalCluster` (worker processes, one per core, one thread each,
every socket on 127.0.0.1, no dashboard); `--scheduler tcp://HOST:PORT` submits to an
existing cluster instead (`dask scheduler` / `dask worker`). Each task is submitted under
its own key (`spec.task_key`): Dask runs a key once, reruns the tasks of a worker that
died on another, and hands each future's result back once; the table drops any second
answer for a key anyway. Rows are written as they finish (`table.ResultTable`), and a
Ctrl-C leaves the table valid: the interrupted sweep reports how many ran and `--resume`
runs only the tasks whose key has no row yet.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from verifly.errors import ExitCode, InputError, VeriflyError
from verifly.jsondata import JsonObject
from verifly.sweep.spec import SweepSpec, Task
from verifly.sweep.table import ResultTable

if TYPE_CHECKING:
    from distributed import Client, Future, LocalCluster

log = logging.getLogger("verifly.sweep")

OnRow = Callable[[JsonObject, "SweepRun"], None]


class ClusterError(VeriflyError):
    """The Dask scheduler cannot be reached or the cluster failed to start."""

    exit_code = ExitCode.SIMULATOR  # exit 5: a lost link, as for the simulator


@dataclass
class SweepRun:
    """How a sweep went: counts as it goes, then the end."""

    total: int  # tasks of this sweep
    skipped: int = 0  # already in the table (--resume)
    submitted: int = 0
    done: int = 0  # rows written by this run
    successes: int = 0  # of all rows of this sweep so far (resumed ones included)
    rows_so_far: int = 0
    lost: list[str] = field(default_factory=list)  # keys Dask gave up on (no row)
    duplicates: int = 0
    interrupted: bool = False
    wall: float = 0.0
    workers: int = 0
    address: str = ""

    @property
    def rate(self) -> float | None:
        return self.successes / self.rows_so_far if self.rows_so_far else None


def warm_worker() -> str:
    """Import the flight code and load the engine on a worker before its first task."""
    from verifly.sweep import task

    task.worker_engine(None, None)
    return str(os.getpid())


@contextlib.contextmanager
def connect(
    scheduler: str | None = None, workers: int | None = None, timeout: float = 10.0
) -> Iterator[Client]:
    """A Dask client: to `scheduler`, or to a fresh loopback LocalCluster of `workers`."""
    from distributed import Client, LocalCluster

    if not logging.getLogger("verifly").isEnabledFor(logging.DEBUG):
        logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler is not None:
        if "://" not in scheduler:
            raise InputError(f"--scheduler {scheduler!r}: expected tcp://HOST:PORT")
        try:
            client = Client(scheduler, timeout=f"{timeout}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ClusterError(
                f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s: {first}"
            ) from None
        try:
            yield client
        finally:
            with contextlib.suppress(Exception):
                client.close(timeout=10)
        return
    n = workers or os.cpu_count() or 1
    try:
        with _ctrl_c_not_inherited():
            cluster = _local_cluster(LocalCluster, n)
    except Exception as exc:
        raise ClusterError(f"could not start a local Dask cluster: {exc}") from None
    client = Client(cluster, set_as_default=False)
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close(timeout=10)
        with contextlib.suppress(Exception):
            cluster.close(timeout=20)


@contextlib.contextmanager
def _ctrl_c_not_inherited() -> Iterator[None]:
    """Spawn the workers with SIGINT ignored (the disposition survives exec).

    A terminal's Ctrl-C goes to the whole process group; this process answers it (the
    table is flushed, the cluster closed), and the workers would only die with a
    traceback each. Workers a nanny restarts later are spawned without this.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _local_cluster(cls: type[LocalCluster], n: int) -> LocalCluster:
    return cls(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
        scheduler_kwargs={"dashboard": False},
        silence_logs=logging.ERROR,
    )


def run_sweep(
    spec: SweepSpec,
    client: Client,
    out: Path,
    *,
    on_row: OnRow | None = None,
    keep_flights: bool = False,
    warm: bool = True,
) -> SweepRun:
    """Run every task of `spec` that has no row in `out/results` yet; rows as they come."""
    from distributed import as_completed

    t0 = time.perf_counter()
    table = ResultTable(out / "results")
    tasks = spec.tasks()
    if keep_flights:
        tasks = [_keeping(t, out / "flights" / t.key) for t in tasks]
    run = SweepRun(total=len(tasks), address=str(client.scheduler.address))
    mine = {t.key for t in tasks}
    previous = [r for r in table.read().to_pylist() if r["key"] in mine]
    run.rows_so_far = len(previous)
    run.successes = sum(1 for r in previous if r["ok"])
    todo: list[Task] = [t for t in tasks if t.key not in table.keys]
    run.skipped = len(tasks) - len(todo)
    futures: list[Future[JsonObject]] = []
    try:
        run.workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        if warm and todo:
            client.run(warm_worker)
        futures = [client.submit(_run, t, key=t.key) for t in todo]
        run.submitted = len(futures)
        for fut in as_completed(futures, loop=client.loop):
            if fut.status != "finished":
                run.lost.append(str(fut.key))
                log.warning("task %s lost: %s", fut.key, fut.exception())
                continue
            row = fut.result()
            fut.release()
            if not table.add(row):
                continue
            run.done += 1
            run.rows_so_far += 1
            run.successes += 1 if row["ok"] else 0
            if on_row is not None:
                on_row(row, run)
    except KeyboardInterrupt:
        run.interrupted = True
        with contextlib.suppress(Exception):
            client.cancel([f for f in futures if not f.done()])
    finally:
        table.flush()
        run.duplicates = table.duplicates
        run.wall = time.perf_counter() - t0
    return run


def _keeping(task: Task, folder: Path) -> Task:
    from dataclasses import replace

    return replace(task, keep_flight=str(folder))


def _run(task: Task) -> JsonObject:
    from verifly.sweep.task import run_task

    return run_task(task)
