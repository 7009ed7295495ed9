"""The scenarios shipped with verifly, by name (data, not code)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

_PACKAGE_DIR = "data/scenarios"
# Worlds too big for the tests that run every bundled scenario (plan, fly, PRISM): the
# city from a mesh is 10^8 grid points at its own step. Named like the others.
_LARGE_DIR = "data/scenarios/large"


def bundled_dir() -> Path:
    return Path(str(resources.files("verifly").joinpath(_PACKAGE_DIR)))


def large_dir() -> Path:
    return Path(str(resources.files("verifly").joinpath(_LARGE_DIR)))


def bundled_names() -> list[str]:
    """The bundled scenarios small enough to plan and fly in a test, by name."""
    return sorted(p.stem for p in bundled_dir().glob("*.toml"))


def large_names() -> list[str]:
    """The bundled worlds too big for that (`city`), by name."""
    return sorted(p.stem for p in large_dir().glob("*.toml"))


def resolve(name_or_path: str) -> Path:
    """A path as given, or the bundled scenario of that name (`demo`)."""
    p = Path(name_or_path)
    if p.exists() or p.suffix:
        return p
    for folder in (bundled_dir(), large_dir()):
        candidate = folder / f"{name_or_path}.toml"
        if candidate.exists():
            return candidate
    return p
