"""`FaultyEngine`: an engine wrapper that fails, times out or answers late on purpose.

Why. The controller must hold, never fly an unchecked or partial plan, and plan again
once the engine recovers; that can only be tested with an engine that misbehaves on
cue. The wrapper delegates to a real engine and injects, per call:

* `fail_after=N`: calls after the first N fail (`EngineError`); `recover_after=M`: and
  from call M on they succeed again;
* `fail_first=N`: the first N affected calls fail (counted among the affected calls
  only, so "the first re-plan fails, the next works" is certain whatever else ran);
* `fail_rate=p`: each call fails with probability p (seeded);
* `slow=s`: each call first waits s wall seconds; if that passes its time-out, the call
  is an `EngineTimeout`, as a real engine would report it;
* `no_scheduler_rate=p`: the answer keeps its value but loses its run (a result without
  a scheduler), which the planner must not read as a path;
* `fail_kinds`: only models whose name starts with one of these are affected (e.g.
  `("new_path",)` to break only re-planning).

`toggle(failing)` switches failure on and off from another thread (tests), and
`calls`, `failures` count what happened; `report()` says, per model name and route
(`text`, `policy`, `explicit:<route>`), how many calls went there and how many were
faulted (`verifly fly --fault-engine` writes it to the report's `fault_engine.json`). `from_spec("fail_after=3,slow=0.5")` builds one
from the `verifly fly --fault-engine` text.

The wrapper passes the inner engine's declaration (`capabilities`) through, so planning
takes the very route the inner engine would (for Storm: the numpy-built explicit
models where they apply), and the faults apply on every route: `solve` (PRISM text),
`solve_explicit` (numpy-built models, keyed by the name of the PRISM model written
beside them) and `solve_policy`. An explicit or policy answer is a path or a policy
rather than a run; there a dropped scheduler is an `EngineError` saying so (what the
planner makes of a run that does not reach the goal).
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable
from pathlib import Path

from verifly.engines.base import (
    Capabilities,
    Engine,
    EngineResult,
    ExplicitRoute,
    ExplicitSolver,
    PrismModel,
    R,
    TextPolicy,
)
from verifly.errors import EngineError, EngineTimeout, InputError


class FaultyEngine(Engine):
    """Wraps `inner`; see the module docstring for the faults."""

    def __init__(
        self,
        inner: Engine,
        *,
        fail_after: int | None = None,
        recover_after: int | None = None,
        fail_first: int = 0,
        fail_rate: float = 0.0,
        slow: float = 0.0,
        no_scheduler_rate: float = 0.0,
        fail_kinds: tuple[str, ...] = (),
        seed: int = 0,
    ) -> None:
        if not 0.0 <= fail_rate <= 1.0 or not 0.0 <= no_scheduler_rate <= 1.0:
            raise ValueError("rates must be in [0, 1]")
        if slow < 0 or fail_first < 0:
            raise ValueError("slow and fail_first must be >= 0")
        self.inner = inner
        self.name = inner.name
        self.fail_after = fail_after
        self.recover_after = recover_after
        self.fail_first = int(fail_first)
        self.affected_calls = 0
        self.fail_rate = float(fail_rate)
        self.slow = float(slow)
        self.no_scheduler_rate = float(no_scheduler_rate)
        self.fail_kinds = tuple(fail_kinds)
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._forced: bool | None = None
        self.calls = 0
        self.failures = 0
        self.stripped = 0
        self._routes: dict[tuple[str, str], list[int]] = {}

    def report(self) -> dict[str, object]:
        """What the drill did: totals, and calls / faults per (model name, route)."""
        with self._lock:
            routes = [
                {"model": m, "route": r, "calls": c, "faults": f}
                for (m, r), (c, f) in sorted(self._routes.items())
            ]
            return dict(calls=self.calls, failures=self.failures, stripped=self.stripped,
                        routes=routes)  # fmt: skip

    def toggle(self, failing: bool | None) -> None:
        """Force every affected call to fail (True) or succeed (False); None: the rules."""
        with self._lock:
            self._forced = failing

    def available(self) -> tuple[bool, str]:
        return self.inner.available()

    def _affects(self, model: PrismModel) -> bool:
        return not self.fail_kinds or any(model.name.startswith(k) for k in self.fail_kinds)

    @property
    def capabilities(self) -> Capabilities:
        return self.inner.capabilities

    def _inject(self, model: PrismModel, route: str, timeout: float) -> bool:
        """Count the call and raise its fault, if any; whether to drop its scheduler."""
        with self._lock:
            self.calls += 1
            n = self.calls
            tally = self._routes.setdefault((model.name, route), [0, 0])
            tally[0] += 1
            affected = self._affects(model)
            fail = False
            if affected:
                self.affected_calls += 1
                if self._forced is not None:
                    fail = self._forced
                else:
                    if self.fail_after is not None and n > self.fail_after:
                        fail = self.recover_after is None or n < self.recover_after
                    if self.fail_rate and self._rng.random() < self.fail_rate:
                        fail = True
                    if self.affected_calls <= self.fail_first:
                        fail = True
            strip = bool(
                affected and self.no_scheduler_rate and self._rng.random() < self.no_scheduler_rate
            )
            tally[1] += strip
        if affected and self.slow > 0:
            time.sleep(min(self.slow, timeout))
            if self.slow >= timeout:
                with self._lock:
                    self.failures += 1
                    tally[1] += 1
                raise EngineTimeout(f"{self.name} (fault injected): no answer within {timeout:g} s")
        if fail:
            with self._lock:
                self.failures += 1
                tally[1] += 1
            raise EngineError(f"{self.name} (fault injected): call {n} failed")
        return strip

    def _dropped(self) -> EngineError:
        with self._lock:
            self.stripped += 1
        return EngineError(f"{self.name}: scheduler dropped (fault injected)")

    def solve(self, model: PrismModel, *, workdir: Path, timeout: float) -> EngineResult:
        strip = self._inject(model, "text", timeout)
        result = self.inner.solve(model, workdir=workdir, timeout=timeout)
        if strip:
            with self._lock:
                self.stripped += 1
            result.run = []
            result.message = (result.message + "; " if result.message else "") + (
                "scheduler dropped (fault injected)"
            )
        return result

    def solve_policy(self, model: PrismModel, *, workdir: Path, timeout: float) -> TextPolicy:
        strip = self._inject(model, "policy", timeout)
        out = self.inner.solve_policy(model, workdir=workdir, timeout=timeout)
        if strip:
            raise self._dropped()
        return out

    def solve_explicit(
        self,
        model: PrismModel,
        route: ExplicitRoute,
        work: Callable[[ExplicitSolver], R],
        *,
        timeout: float,
    ) -> R:
        strip = self._inject(model, f"explicit:{route}", timeout)
        out = self.inner.solve_explicit(model, route, work, timeout=timeout)
        if strip:
            raise self._dropped()
        return out


def from_spec(inner: Engine, spec: str) -> FaultyEngine:
    """`"fail_after=3,recover_after=6,fail_first=1,slow=0.5,fail_rate=0.1,seed=2,kinds=new_path"`."""
    ints: dict[str, int | None] = {
        "fail_after": None, "recover_after": None, "fail_first": 0, "seed": 0,
    }  # fmt: skip
    floats = {"fail_rate": 0.0, "slow": 0.0, "no_scheduler_rate": 0.0}
    kinds: tuple[str, ...] = ()
    for part in filter(None, (p.strip() for p in spec.split(","))):
        key, sep, value = part.partition("=")
        key = key.strip()
        try:
            if key in ints and sep:
                ints[key] = int(value)
            elif key in floats and sep:
                floats[key] = float(value)
            elif key == "kinds" and sep:
                kinds = tuple(v for v in value.split("+") if v)
            else:
                raise ValueError(f"unknown item {part!r}")
        except ValueError as exc:
            raise InputError(
                f"--fault-engine {spec!r}: {exc} (keys: fail_after, recover_after, fail_first,"
                " fail_rate,"
                " slow, no_scheduler_rate, seed, kinds)"
            ) from None
    try:
        return FaultyEngine(
            inner,
            fail_after=ints["fail_after"],
            recover_after=ints["recover_after"],
            fail_first=ints["fail_first"] or 0,
            fail_rate=floats["fail_rate"],
            slow=floats["slow"],
            no_scheduler_rate=floats["no_scheduler_rate"],
            fail_kinds=kinds,
            seed=ints["seed"] or 0,
        )
    except ValueError as exc:
        raise InputError(f"--fault-engine {spec!r}: {exc}") from None
