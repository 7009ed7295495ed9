"""Probabilities are written exactly: every command of every model sums to exactly 1,
and PRISM's `-exact` accepts the bundled stochastic models with Storm's exact value."""

from __future__ import annotations

import re
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from verifly.crosscheck import scenario_model, storm_value
from verifly.engines.prism.engine import PrismEngine
from verifly.model.prism_model import PrismModel
from verifly.model.probabilities import distribution, exact, prob_text
from verifly.model.stochastic import build_wind_model
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.world import Box, Grid, World


def _storm_exact(path: Path, objective: str) -> float:
    return storm_value(str(path), objective, True)[0]


def test_prob_text_is_exact_and_short() -> None:
    assert prob_text(Fraction(1, 40)) == "0.025"
    assert prob_text(Fraction(1, 3)) == "1/3"
    assert prob_text(Fraction(1)) == "1"
    assert prob_text(Fraction(7, 10)) == "0.7"
    assert exact(1 - 0.9) == Fraction(1, 10)  # 0.09999999999999998 is read as meant
    assert exact(0.9) == Fraction(9, 10) and exact(0.3333333333333333) == Fraction(1, 3)
    assert 1 - exact(0.9) == Fraction(1, 10)


@given(st.fractions(min_value=0, max_value=1, max_denominator=10**6))
def test_prob_text_round_trips(p: Fraction) -> None:
    t = prob_text(p)
    assert Fraction(t) == p if "/" not in t else Fraction(*map(int, t.split("/"))) == p


@given(st.lists(st.integers(1, 1000), min_size=1, max_size=6))
def test_distribution_sums_to_one(ws: list[int]) -> None:
    total = sum(ws)
    floats = [w / total for w in ws]  # float shares: their sum is often not exactly 1
    out = distribution([exact(f) for f in floats])
    assert sum(out) == 1 and all(p >= 0 for p in out)
    assert all(abs(float(a) - b) < 1e-12 for a, b in zip(out, floats, strict=True))


_BRANCH = re.compile(r"(?:^|\+)\s*([0-9./]+)\s*:")


def command_sums(text: str) -> list[Fraction]:
    sums = []
    for line in text.splitlines():
        if "->" in line and " : " in line:
            rhs = line.split("->", 1)[1]
            if not re.match(r"\s*[0-9./]+\s*:", rhs):
                continue  # one update, no probabilities
            sums.append(sum((Fraction(p) for p in _BRANCH.findall(rhs)), Fraction(0)))
    return sums


@pytest.mark.parametrize("name", ["wind", "prob_drone"])
def test_bundled_models_sum_to_exactly_one(name: str) -> None:
    text = scenario_model(load_scenario(resolve(name))).text
    sums = command_sums(text)
    assert sums and all(s == 1 for s in sums)
    assert "9999999" not in text and "0000000" not in text  # no float artefacts


def test_wind_with_thirds() -> None:
    grid = Grid(100.0, (0.0, 0.0, 0.0), (4, 4, 4))
    world = World(grid, (0.0, 0.0, 0.0), (300.0, 300.0, 300.0))
    text = build_wind_model(world, success=0.7).text  # 0.3 over 4 sideways drifts
    assert "0.075 :" in text and all(s == 1 for s in command_sums(text))


def _small_wind() -> PrismModel:
    grid = Grid(100.0, (0.0, 0.0, 0.0), (6, 5, 1))
    world = World(grid, (0.0, 0.0, 0.0), (500.0, 400.0, 0.0))
    world.add_object(Box((200.0, 0.0, 0.0), (200.0, 200.0, 0.0)))
    return build_wind_model(world, success=0.7)  # drifts of 0.15 each side


@pytest.mark.prism
@pytest.mark.parametrize("name", ["small wind", "prob_drone"])
def test_prism_exact_equals_storm_exact(name: str, tmp_path: Path, needs_prism: str) -> None:
    """`-exact` accepts the models (a float artefact would be refused) with Storm's exact
    value. The bundled `wind` takes PRISM's exact engine two minutes: a smaller one here,
    the bundled one in `test_prism_scenarios` by interval iteration."""
    bundled = name == "prob_drone"
    model = scenario_model(load_scenario(resolve(name))) if bundled else _small_wind()
    model.write(tmp_path / "storm")
    want = _storm_exact(tmp_path / "storm" / f"{model.name}.pm", model.objective)
    got, note, _ = PrismEngine(needs_prism).value(model, workdir=tmp_path, timeout=300,
                                                  method="exact")  # fmt: skip
    assert note == "exact rational arithmetic"
    assert abs(got - want) <= 1e-12
