"""What a sweep runs: the scenario, its seeds, its `--vary` values, and one key per task.

`--vary KEY=V1,V2,...` names a scenario key by its dotted path (`wind.success`,
`battery.capacity`, `safety_margin`, `sim.wind.gust`); each value is read as a TOML value
(`0.8`, `30`, `"downwind"`, `[0, 1, 0]`, split on top-level commas) and every variant is
validated through the same pydantic schema as a scenario file (`scenario_from_dict`)
before any task starts, so a key that does not exist or a value that fails validation
is one `InputError` naming the key. Tasks are the product of every variant with every
seed; a task's key is a hash of the resolved scenario, the variant and the seed, so a
retried or resumed task is the same row, never a second one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel

from verifly.errors import InputError, ScenarioError
from verifly.scenario import Scenario, ScenarioFile, scenario_from_dict

GUSTS = ("model", "physics")


@dataclass(frozen=True)
class Task:
    """One mission (or one plan) of a sweep: what a worker needs, nothing it must read."""

    key: str
    seed: int
    params: tuple[tuple[str, object], ...]  # the --vary values of this variant, in order
    scenario: Scenario
    plan_only: bool = False
    gusts: str = "model"
    drift_success: float | None = None  # fault: the flights' wind success, not the plan's
    keep_flight: str | None = None  # a folder to keep the flight's report in (else discarded)
    clock_speed: float | None = None  # idle (and paced) simulated s per wall s; None: scenario's

    @property
    def params_json(self) -> str:
        return json.dumps(dict(self.params), sort_keys=True)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the variants (scenario per parameter set) and the seeds."""

    source: str
    variants: tuple[tuple[tuple[tuple[str, object], ...], Scenario], ...]
    seeds: tuple[int, ...]
    vary_keys: tuple[str, ...] = ()
    plan_only: bool = False
    gusts: str = "model"
    drift_success: float | None = None
    clock_speed: float | None = None  # not in the key: it changes how fast, not what, is flown

    def tasks(self) -> list[Task]:
        out = []
        for params, scenario in self.variants:
            for seed in self.seeds:
                out.append(
                    Task(
                        key=task_key(self, params, seed, scenario),
                        seed=seed,
                        params=params,
                        scenario=scenario,
                        plan_only=self.plan_only,
                        gusts=self.gusts,
                        drift_success=self.drift_success,
                        clock_speed=self.clock_speed,
                    )
                )
        return out


def task_key(
    spec: SweepSpec, params: Sequence[tuple[str, object]], seed: int, scenario: Scenario
) -> str:
    """Same resolved scenario (object files read), variant, seed and mode: same key (a
    Dask key and a row id), wherever the file was named from."""
    resolved = repr(dataclasses.replace(scenario, source=""))
    ident = json.dumps(
        {
            "scenario": hashlib.sha256(resolved.encode()).hexdigest(),
            "params": [[k, v] for k, v in params],
            "seed": seed,
            "plan_only": spec.plan_only,
            "gusts": spec.gusts,
            "drift_success": spec.drift_success,
        },
        sort_keys=True,
    )
    return f"verifly-{seed}-{hashlib.sha256(ident.encode()).hexdigest()[:16]}"


def parse_seeds(text: str) -> tuple[int, ...]:
    """`A:B` (A up to B-1, like a Python range) or a single seed `N`."""
    try:
        if ":" in text:
            a, b = (int(x) for x in text.split(":", 1))
        else:
            a = int(text)
            b = a + 1
    except ValueError:
        raise InputError(f"--seeds {text!r}: expected A:B (whole numbers) or N") from None
    if a < 0 or b <= a:
        raise InputError(f"--seeds {text!r}: need 0 <= A < B")
    return tuple(range(a, b))


def _split_values(text: str) -> list[str]:
    """Split on commas outside brackets and quotes (`[0,1,0],[1,0,0]` is two values)."""
    parts, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
            continue
        cur += ch
    parts.append(cur.strip())
    return parts


def _toml_value(key: str, text: str) -> object:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        # A bare word is a string (drift=downwind), as a user would type it.
        if text and all(c.isalnum() or c in "_-." for c in text):
            return text
        raise InputError(
            f"--vary {key}: {text!r} is not a value (a number, string or list)"
        ) from None


def _check_key(key: str) -> None:
    """The dotted path must name a field of the scenario schema."""
    import difflib

    model: type[BaseModel] = ScenarioFile
    parts = key.split(".")
    for i, part in enumerate(parts):
        fields = model.model_fields
        if part not in fields:
            close = difflib.get_close_matches(part, list(fields), n=1)
            hint = f" (did you mean {'.'.join([*parts[:i], close[0]])!r}?)" if close else ""
            raise InputError(f"--vary {key}: no such scenario key{hint}")
        if i == len(parts) - 1:
            return
        ann = fields[part].annotation
        nxt = next(
            (
                c
                for c in (ann, *getattr(ann, "__args__", ()))
                if isinstance(c, type) and issubclass(c, BaseModel)
            ),
            None,
        )
        if nxt is None:
            raise InputError(f"--vary {key}: {'.'.join(parts[: i + 1])} has no sub-keys")
        model = nxt


def parse_vary(items: Sequence[str]) -> list[tuple[str, list[object]]]:
    """`KEY=V1,V2` options as (key, values); unknown keys fail here, naming the key."""
    out: list[tuple[str, list[object]]] = []
    for item in items:
        key, sep, rest = item.partition("=")
        key = key.strip()
        if not sep or not key or not rest.strip():
            raise InputError(f"--vary {item!r}: expected KEY=V1,V2,...")
        _check_key(key)
        if any(k == key for k, _ in out):
            raise InputError(f"--vary {key}: given twice")
        out.append((key, [_toml_value(key, v) for v in _split_values(rest)]))
    return out


def _set(data: dict[str, object], key: str, value: object) -> dict[str, object]:
    out = json.loads(json.dumps(data))  # a deep copy of plain TOML data
    node = out
    parts = key.split(".")
    for part in parts[:-1]:
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        node = child
    node[parts[-1]] = value
    return out


def build_spec(
    scenario_path: Path,
    *,
    seeds: Sequence[int],
    vary: Sequence[str] = (),
    plan_only: bool = False,
    gusts: str = "model",
    drift_success: float | None = None,
    clock_speed: float | None = None,
) -> SweepSpec:
    """Read the scenario, make and validate every variant; `InputError` names the key."""
    try:
        text = scenario_path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ScenarioError(str(scenario_path), ["file not found"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(scenario_path), [f"cannot read: {exc}"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(scenario_path), [f"not valid TOML: {exc}"]) from None
    if gusts not in GUSTS:
        raise InputError(f"--gusts {gusts!r}: choose model or physics")
    if drift_success is not None and not 0 < drift_success <= 1:
        raise InputError(f"--fault-drift-success {drift_success}: must be in (0, 1]")
    if clock_speed is not None and not 0 < clock_speed <= 10_000:
        raise InputError(f"--clock-speed {clock_speed}: must be in (0, 10000]")
    axes = parse_vary(vary)
    variants = []
    for combo in itertools.product(*[[(k, v) for v in vals] for k, vals in axes]):
        variant = dict(data)
        for k, v in combo:
            variant = _set(variant, k, v)
        try:
            scenario = scenario_from_dict(
                variant, source=str(scenario_path), base_dir=scenario_path.parent, text=text
            )
        except ScenarioError as exc:
            where = ", ".join(f"{k}={v!r}" for k, v in combo) or "the scenario"
            raise InputError(f"--vary {where}: {'; '.join(exc.problems)}") from None
        variants.append((tuple(combo), scenario))
    base = variants[0][1]
    # Without [wind] (model) or [sim.wind] (physics) the flights have no gusts: the seed
    # then drives only the probabilistic drones.
    if drift_success is not None and base.wind is None:
        raise InputError("--fault-drift-success needs a [wind] section to contradict")
    return SweepSpec(
        source=str(scenario_path),
        variants=tuple(variants),
        seeds=tuple(seeds),
        vary_keys=tuple(k for k, _ in axes),
        plan_only=plan_only,
        gusts=gusts,
        drift_success=drift_success,
        clock_speed=clock_speed,
    )
