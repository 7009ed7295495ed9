"""The results table: one Parquet row per task, written as the tasks finish.

The table is a folder of Parquet files (`results/part-*.parquet`, one schema), read as
one table with `pyarrow.parquet.read_table(folder)` (or pandas, polars, DuckDB). Rows are
buffered and written a batch at a time, each file written under a temporary name and
renamed into place, so at any instant — a Ctrl-C, a crash, a killed machine — every file
in the folder is a whole Parquet file and the table is valid; at most the unflushed
batch is lost, and `--resume` runs it again. A key is written once: a row whose key is
already in the table (a retried task's second answer) is dropped.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from verifly.jsondata import JsonObject

SCHEMA = pa.schema(
    [
        ("key", pa.string()),
        ("seed", pa.int64()),
        ("variant", pa.string()),  # "wind.success=0.8, safety_margin=50", or "-"
        ("params", pa.string()),  # the same as JSON
        ("mode", pa.string()),  # plan | fly/model | fly/physics
        ("outcome", pa.string()),  # goal, collision, timeout, ... | planned, unreachable
        ("ok", pa.bool_()),
        ("exit_code", pa.int64()),
        ("message", pa.string()),
        ("moves", pa.int64()),
        ("waits", pa.int64()),
        ("drifts", pa.int64()),  # injected gusts that moved the drone (--gusts model)
        ("battery_left", pa.int64()),
        ("min_clearance_m", pa.float64()),  # closest approach to an obstacle
        ("sim_time", pa.float64()),  # simulated seconds from take-off to the end
        ("wall_time", pa.float64()),  # the mission's wall seconds
        ("probability", pa.float64()),  # the first plan's certified probability
        ("expected_moves", pa.float64()),
        ("engine", pa.string()),
        ("engine_time", pa.float64()),  # wall seconds of the first plan's engine call
        ("states", pa.int64()),
        ("worker", pa.string()),
        ("task_wall", pa.float64()),  # wall seconds of the whole task on its worker
    ]
)
COLUMNS = tuple(SCHEMA.names)


class ResultTable:
    """Append-only, crash-safe Parquet rows in `folder`, unique by key."""

    def __init__(self, folder: Path, *, batch: int = 16, every: float = 2.0) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.batch, self.every = batch, every
        self._pending: list[JsonObject] = []
        self._last = time.monotonic()
        self.keys: set[str] = set(self.read().column("key").to_pylist()) if self.files() else set()
        self.duplicates = 0  # answers dropped because their key was already a row

    def files(self) -> list[Path]:
        return sorted(self.folder.glob("part-*.parquet"))

    def add(self, row: JsonObject) -> bool:
        """Queue a row; False (and dropped) when its key is already in the table."""
        if row["key"] in self.keys:
            self.duplicates += 1
            return False
        self.keys.add(row["key"])
        self._pending.append({c: row.get(c) for c in COLUMNS})
        if len(self._pending) >= self.batch or time.monotonic() - self._last >= self.every:
            self.flush()
        return True

    def flush(self) -> None:
        """Write the queued rows as one whole file (temporary name, then rename)."""
        self._last = time.monotonic()
        if not self._pending:
            return
        table = pa.Table.from_pylist(self._pending, schema=SCHEMA)
        name = f"part-{time.time_ns():020d}-{uuid.uuid4().hex[:8]}.parquet"
        tmp = self.folder / f".{name}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.folder / name)
        self._pending = []

    def read(self) -> pa.Table:
        """Every row written so far (the first row of a key, should a file repeat one)."""
        parts = [pq.read_table(p, schema=SCHEMA) for p in self.files()]
        table = pa.concat_tables(parts) if parts else SCHEMA.empty_table()
        return unique_keys(table)


def unique_keys(table: pa.Table) -> pa.Table:
    seen: set[str] = set()
    keep = []
    for i, k in enumerate(table.column("key").to_pylist()):
        if k not in seen:
            seen.add(k)
            keep.append(i)
    return table if len(keep) == table.num_rows else table.take(keep)


def rows_of(table: pa.Table, keys: Iterable[str] | None = None) -> list[JsonObject]:
    """Rows as dicts, optionally only those whose key is in `keys`."""
    rows = table.to_pylist()
    if keys is None:
        return rows
    wanted = set(keys)
    return [r for r in rows if r["key"] in wanted]
