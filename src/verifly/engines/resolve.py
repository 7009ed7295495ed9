"""Which engine runs, and why: flag, then scenario, then $VERIFLY_ENGINE, then installed.

Like pipx's backend resolver, the answer comes with its reason, so `verifly plan` can
say "storm (from --engine)" or "storm (default: first engine that runs here)". A PRISM
engine is only returned after `available()` has run it (found on PATH is not enough).

Given what the mission needs (`mission_needs`: objective, deterministic or stochastic,
policy, the explicit route that exists for its features, the encoding asked for), the
engine must also fit it by its declaration (`Engine.capabilities`): a chosen engine that
does not is bad input saying why in one line; with no choice, the first engine that
runs here and fits is taken.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING

from verifly.engines.base import Engine, ExplicitRoute, Needs
from verifly.errors import EngineUnavailable, InputError

if TYPE_CHECKING:
    from verifly.model.features import Mission

ENV_VAR = "VERIFLY_ENGINE"
ENGINE_NAMES = ("storm", "prism")


def _normalise(choice: str, source: str) -> str:
    name = choice.strip().lower()
    if name not in ENGINE_NAMES:
        close = difflib.get_close_matches(name, ENGINE_NAMES, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InputError(
            f"{source}: unknown engine {choice!r}{hint}; choose from {', '.join(ENGINE_NAMES)}"
        )
    return name


def mission_needs(features: Mission, encoding: str = "auto") -> Needs:
    """What a mission with `features` asks of an engine (one place decides it).

    Wind or one probabilistic drone: a policy of max probability then fewest expected
    moves (explicit routes `wind` / `prob_drone`). Battery, cost areas, known drones:
    fewest time steps (`costs`, `known_drones`; known drones with cost areas have the
    text route only). Nothing: fewest moves (`grid`).
    """
    route: ExplicitRoute | None
    if features.stochastic:
        kinds = list(features.stochastic_features)
        route = None if len(kinds) > 1 else "wind" if kinds == ["wind"] else "prob_drone"
        return Needs("max_prob_then_min_expected", "stochastic", True, route, encoding)
    if features.known_drones:
        route = None if features.cost_areas else "known_drones"
        return Needs("min_time_steps", "deterministic", False, route, encoding)
    if features.battery or features.cost_areas:
        return Needs("min_time_steps", "deterministic", False, "costs", encoding)
    return Needs("min_moves", "deterministic", False, "grid", encoding)


def fits(engine: Engine, needs: Needs | None) -> str | None:
    """Why `engine` does not fit `needs` (one line), or None when it does."""
    return None if needs is None else engine.capabilities.why_not(needs, engine.name)


def make_engine(name: str, prism_path: str | None = None) -> Engine:
    """An engine by name, checked to run here; `EngineUnavailable` says why not."""
    if name == "storm":
        from verifly.engines.storm.engine import StormEngine

        engine: Engine = StormEngine()
    else:
        try:
            from verifly.engines.prism.engine import PrismEngine
        except ImportError as exc:
            raise EngineUnavailable(
                f"the PRISM engine is not part of this install ({exc})"
            ) from None
        engine = PrismEngine(prism_path)
    ok, why = engine.available()
    if not ok:
        raise EngineUnavailable(f"engine {name!r} cannot run: {why}")
    return engine


def resolve_engine(
    cli_choice: str | None,
    scenario_choice: str | None,
    env: Mapping[str, str] | None = None,
    prism_path: str | None = None,
    needs: Needs | None = None,
) -> tuple[Engine, str]:
    """Pick the engine and say which source decided.

    `env` defaults to `os.environ` (read for `VERIFLY_ENGINE`). With no choice anywhere,
    Storm is used when stormpy imports, else PRISM when it runs. With `needs`, the
    engine must fit them by its declaration (`InputError` naming the source and why
    not; with no choice, engines that do not fit are passed over).
    """
    env = os.environ if env is None else env
    if needs is not None and needs.encoding == "explicit" and needs.explicit_route is None:
        # No engine's matter: the mission has no numpy-built twin at all.
        raise InputError(
            f"the explicit encoding has no model for this mission ({needs.describe()}); "
            "use the lean encoding"
        )
    for choice, source in (
        (cli_choice, "--engine"),
        (scenario_choice, "scenario planning.engine"),
        (env.get(ENV_VAR) or None, f"${ENV_VAR}"),
    ):
        if choice:
            name = _normalise(choice, source)
            engine = make_engine(name, prism_path)
            why = fits(engine, needs)
            if why is not None:
                assert needs is not None
                raise InputError(f"{source}: {why}, and this mission needs {needs.describe()}")
            return engine, f"{name} (from {source})"
    problems = []
    for name in ENGINE_NAMES:
        try:
            engine = make_engine(name, prism_path)
        except EngineUnavailable as exc:
            problems.append(str(exc))
            continue
        why = fits(engine, needs)
        if why is None:
            return engine, f"{name} (default: first engine that runs here)"
        problems.append(why)
    raise EngineUnavailable("no engine can run: " + "; ".join(problems))
