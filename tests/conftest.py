"""Shared test set-up: hypothesis kept bounded, and the one `needs_prism` fixture.

`needs_prism` (used by every `prism`-marked test) gives the PRISM executable, or skips
with the reason when PRISM cannot run here. In CI (`CI=true`) with the shared PRISM build
present (`../shared/tools/prism/bin/prism`), a PRISM that does not run is a failure,
not a skip: CI must test against the real tool.
"""

from __future__ import annotations

import gc
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "verifly",
    deadline=None,
    max_examples=int(os.environ.get("VERIFLY_HYPOTHESIS_EXAMPLES", "60")),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.load_profile("verifly")


@pytest.fixture(autouse=True)
def _no_gc_during_hypothesis(request: pytest.FixtureRequest) -> Iterator[None]:
    """Collect garbage before a hypothesis test and keep the cyclic GC off during it.

    Hypothesis parses each test's source (`inspect.getsource` -> `ast.parse`). On CPython
    3.11 a finalizer that the GC runs in the middle of that parse (say, of a client's
    pending tornado task left by an earlier simulator test) can trip "SystemError: AST
    constructor recursion depth mismatch" (python/cpython#106905). Seen once in a full run.
    """
    uses_hypothesis = getattr(request.function, "is_hypothesis_test", False) or (
        "stateful" in request.node.nodeid
    )
    if not uses_hypothesis:
        yield
        return
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


SHARED_PRISM = Path(__file__).resolve().parents[2] / "shared" / "tools" / "prism" / "bin" / "prism"


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def prism_must_run() -> bool:
    """Whether PRISM has to run here: in CI, with the shared PRISM build present."""
    return _in_ci() and SHARED_PRISM.exists()


@pytest.fixture(scope="session")
def prism_exe() -> str:
    """The PRISM executable that runs here (``prism -version`` answered)."""
    from verifly.engines.prism import PrismEngine

    exe = os.environ.get("VERIFLY_PRISM") or shutil.which("prism")
    ok, why = PrismEngine(exe).available() if exe else (False, "PRISM not on PATH")
    if ok:
        assert exe is not None
        return exe
    reason = f"PRISM cannot run here: {why}"
    if _in_ci() and SHARED_PRISM.exists():  # as prism_must_run
        pytest.fail(f"CI has PRISM at {SHARED_PRISM} but a prism test could not use it: {why}")
    pytest.skip(reason)


@pytest.fixture
def needs_prism(prism_exe: str) -> str:
    """For `prism`-marked tests: PRISM's path, or skip (fail in CI) saying why."""
    return prism_exe


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every `prism`-marked test gets `needs_prism`, so none can run without PRISM."""
    for item in items:
        if item.get_closest_marker("prism") and "needs_prism" not in getattr(
            item, "fixturenames", ()
        ):
            item.fixturenames.append("needs_prism")  # type: ignore[attr-defined]
