"""`verifly sweep`: many missions on Dask, and the guarantee tested against the flights.

    spec = build_spec(path, seeds=range(20), vary=["wind.success=0.8,0.9"])
    with connect(workers=2) as client:
        run = run_sweep(spec, client, out)
    summary = summarise(spec, run, out)

`spec` (what runs, validated), `task` (one mission on a worker), `table` (the Parquet
rows), `runner` (Dask), `stats` (the verdict), `report` (summary and figure). The steps
above are `verifly.sweep(...)`, the function (`verifly.api.sweep`): the attribute
`verifly.sweep` stays that function, and this package is reached by its full name
(`from verifly.sweep import build_spec`).
"""

from verifly.sweep.report import draw, render_text, summarise, write_summary
from verifly.sweep.runner import ClusterError, SweepRun, connect, run_sweep
from verifly.sweep.spec import SweepSpec, Task, build_spec, parse_seeds, parse_vary
from verifly.sweep.table import ResultTable

__all__ = [
    "ClusterError",
    "ResultTable",
    "SweepRun",
    "SweepSpec",
    "Task",
    "build_spec",
    "connect",
    "draw",
    "parse_seeds",
    "parse_vary",
    "render_text",
    "run_sweep",
    "summarise",
    "write_summary",
]
