"""`verifly check --cross-check`: one model, independent solvers, their largest difference.

The bundled `demo` is deterministic (a fewest-moves path): every method must give the
same integer. The bundled `wind` is probabilistic: the sound value must lie within the
stated precision (1e-6 relative) of the exact rational value. PRISM joins in where it
runs (in CI it must: `tests/test_prism_scenarios.py` checks every bundled scenario);
where it is absent the report must say so rather than fail.
"""

from __future__ import annotations

import json
import math
import time

import pytest

from verifly.cli.main import main
from verifly.crosscheck import PRECISION, cross_check
from verifly.engines.prism.engine import PrismEngine
from verifly.scenario import scenario_from_dict
from verifly.world import World

pytestmark = pytest.mark.timeout(120)


def _run(capsys: pytest.CaptureFixture[str], name: str) -> tuple[int, dict, float]:
    t = time.monotonic()
    code = main(["check", name, "--cross-check", "--json"])
    wall = time.monotonic() - t
    return code, json.loads(capsys.readouterr().out), wall


def _values(xc: dict) -> dict[str, float | None]:
    return {m["method"]: m["value"] for m in xc["methods"]}


def test_demo_all_methods_equal(capsys: pytest.CaptureFixture[str], prism_must_run: bool) -> None:
    code, out, wall = _run(capsys, "demo")
    xc = out["cross_check"]
    v = _values(xc)
    assert code == 0 and xc["agree"]
    assert v["storm-sound"] == v["storm-exact"] == 39.0  # the seed's demo: 39 moves
    assert xc["largest_difference"] == 0.0
    exact = next(m for m in xc["methods"] if m["method"] == "storm-exact")
    assert exact["exact"] == "39"
    prism_ok = PrismEngine().available()[0]
    assert (v["prism"] is not None) == prism_ok
    if prism_must_run:
        assert prism_ok, "CI has PRISM: the cross-check must run it"
    if prism_ok:
        assert v["prism"] == 39.0
    print(
        f"FIGURE cross-check demo: {xc['objective']} on {xc['states']} states: "
        f"storm-sound {v['storm-sound']}, storm-exact {v['storm-exact']}, prism {v['prism']}; "
        f"largest difference {xc['largest_difference']}; {wall:.1f} s"
    )


def test_wind_sound_within_precision_of_exact(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, wall = _run(capsys, "wind")
    xc = out["cross_check"]
    v = _values(xc)
    assert code == 0 and xc["agree"]
    sound, exact = v["storm-sound"], v["storm-exact"]
    assert sound is not None and exact is not None
    assert 0.99 < exact < 1.0  # drifts can always be corrected, but not surely
    assert abs(sound - exact) <= PRECISION * max(1.0, exact)
    assert xc["largest_difference"] == pytest.approx(
        max(abs(x - exact) for k, x in v.items() if x is not None and k != "storm-exact")
    )
    print(
        f"FIGURE cross-check wind: {xc['objective']} on {xc['states']} states: "
        f"storm-sound {sound!r}, storm-exact {exact!r}, prism {v['prism']}; largest "
        f"difference {xc['largest_difference']:.3g} (tolerance {xc['tolerance']:g}); "
        f"{wall:.1f} s"
    )


def test_unreachable_goal_agrees_on_infinity() -> None:
    sc = scenario_from_dict({
        "name": "walled",
        "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 600, "y_max": 300, "z_max": 100,
        "start_x": 0, "start_y": 100, "start_z": 0,
        "goal_x": 500, "goal_y": 100, "goal_z": 0,
        "objects": [{"name": "TemplateCube_wall", "min": [250, -100, -100], "max": [300, 400, 200]}],
    })  # fmt: skip
    assert not World.from_scenario(sc).blocked.all()
    xc = cross_check(sc, prism=False)
    assert xc.agree and xc.largest_difference == 0.0
    assert math.isinf(xc.value("storm-sound")) and math.isinf(xc.value("storm-exact"))  # type: ignore[arg-type]


def test_human_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "battery_costs", "--cross-check"]) == 0
    text = capsys.readouterr().out
    assert "storm-sound" in text and "storm-exact" in text and "prism" in text
    assert "largest difference 0 " in text and ": agree" in text
