"""Fly the `wind` mission once per seed on Dask and read the rows as a table.

    python examples/sweep_to_pandas.py

`SweepResult.rows` is a pyarrow Table, one row per flight (the columns of
`verifly.sweep.table.SCHEMA`); `rows.to_pandas()` makes a DataFrame where pandas is
installed (verifly does not need it), `rows.to_pylist()` a list of dicts anywhere.
`verdict` is the exact binomial test of the flights against the certified probability.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import verifly


def table(rows: Any) -> Any:
    """The rows as a pandas DataFrame, or as a list of dicts without pandas."""
    try:
        import pandas  # noqa: F401
    except ImportError:
        return rows.to_pylist()
    return rows.to_pandas()


def run(
    out: Path | None = None,
    seeds: Iterable[int] = range(4),
    workers: int = 1,
    clock_speed: float = 100.0,
) -> verifly.SweepResult:
    result = verifly.sweep("wind", seeds=seeds, workers=workers, clock_speed=clock_speed, out=out)
    flights = table(result.rows)
    if isinstance(flights, list):
        ok = sum(1 for r in flights if r["ok"])
        print(f"{ok} of {len(flights)} flights at the goal (pandas not installed: dicts)")
    else:
        print(flights[["seed", "outcome", "moves", "drifts", "probability"]])
    for v in result.summary["variants"]:
        lo, hi = v["interval"]
        print(f"success {v['rate']:.3f}, 95% CI [{lo:.3f}, {hi:.3f}], certified {v['certified']}")
    print(f"{result.verdict} (exit {result.exit_code}); table in {result.out / 'results'}")
    return result


def main() -> None:
    run()


if __name__ == "__main__":
    main()
