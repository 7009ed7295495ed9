"""Three-component tuples (points, sizes, grid indices) and their checked constructors.

`tuple(f(c) for c in xs)` is typed `tuple[float, ...]`, not a triple; building triples with
`vec3` / `index3` unpacks exactly three components (a `ValueError` otherwise), so the
length is checked where the tuple is made instead of being waved through by an ignore comment.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import SupportsFloat, SupportsInt

Vec3 = tuple[float, float, float]
Index3 = tuple[int, int, int]


def vec3(values: Iterable[SupportsFloat]) -> Vec3:
    """The three components of `values` as floats (ValueError unless there are three)."""
    x, y, z = values
    return (float(x), float(y), float(z))


def index3(values: Iterable[SupportsInt]) -> Index3:
    """The three components of `values` as ints, `int()` of each (ValueError unless three)."""
    x, y, z = values
    return (int(x), int(y), int(z))
