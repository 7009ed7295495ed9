"""`PrismModel`: a model in the PRISM language, with what to ask of it.

The model builders (`verifly.model`) make it and the engines (`verifly.engines`) check it,
so it lives here, below both: a layer hands down the types it shares.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from verifly.triples import Index3, index3

Valuation = Mapping[str, int]


@dataclass(frozen=True)
class PrismModel:
    """A model in the PRISM language, with what to ask of it.

    `objective` is the property whose optimal strategy is wanted, e.g.
    `Rmin=? [ F "goal" ]` (minimal expected moves) or `Pmax=? [ F "goal" ]`. PRISM files
    written from it open unchanged in PRISM 4.x.
    """

    name: str
    text: str
    objective: str
    extra_properties: tuple[str, ...] = ()
    position: Callable[[Valuation], tuple[int, int, int]] | None = None
    move_actions: tuple[str, ...] = ()
    variables: tuple[str, ...] = ()
    meta: Mapping[str, object] = field(default_factory=dict)

    def meta_point(self, key: str) -> Index3 | None:
        """`meta[key]` as a grid point, None when absent (builders put tuples or lists there)."""
        value = self.meta.get(key)
        if value is None:
            return None
        if not isinstance(value, tuple | list) or len(value) != 3:
            raise ValueError(f"model {self.name}: meta {key!r} is not a grid point: {value!r}")
        return index3(value)

    @property
    def properties_text(self) -> str:
        return "".join(p + "\n" for p in (self.objective, *self.extra_properties))

    def write(self, folder: Path) -> tuple[Path, Path]:
        """Write `<name>.pm` and `<name>.props` into a run folder; returns both paths."""
        folder.mkdir(parents=True, exist_ok=True)
        model_path = folder / f"{self.name}.pm"
        props_path = folder / f"{self.name}.props"
        model_path.write_text(self.text, encoding="utf-8")
        props_path.write_text(self.properties_text, encoding="utf-8")
        return model_path, props_path
