"""Plan the bundled demo mission and read the certified path.

    python examples/plan_demo.py

The plan is what `verifly plan demo` prints: `to_json()` is its `--json` output, and the
run folder (`out`, default `runs/plan-TIME`) holds the model the engine checked.
"""

from __future__ import annotations

from pathlib import Path

import verifly


def run(out: Path | None = None) -> verifly.Plan:
    scenario = verifly.load("demo")  # a bundled name; a path to a TOML file works too
    plan = verifly.plan(scenario, out=out)
    print(f"{scenario.name}: {plan.moves} moves ({plan.objective} = {plan.value:g})")
    print(f"  from {plan.path[0]} to {plan.path[-1]}; certificate: {plan.precision}")
    print(f"  model {plan.model_file}: {plan.states:,} states")
    return plan


def main() -> None:
    run()


if __name__ == "__main__":
    main()
