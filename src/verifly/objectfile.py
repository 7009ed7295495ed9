"""The seed's object file: one box per line, `x_min, y_min, z_min, x_max, y_max, z_max`.

Coordinates are Unreal centimetres (z up), as in the scenario file. Blank lines and
lines starting with `#` are ignored so a user can annotate a file. Every bad line is
reported with the file name and line number; writing never replaces an existing file
unless asked to.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from verifly.errors import ObjectFileError
from verifly.textfile import OBJECT_FILE_LIMIT, UnreadableFile, read_text
from verifly.triples import vec3
from verifly.world import Box

FIELDS = ("x_min", "y_min", "z_min", "x_max", "y_max", "z_max")
# A scenario's `objects_file` with one of these suffixes is a mesh (`verifly.meshes`),
# with any other this line format.
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".gltf", ".glb", ".off")


def parse_object_line(text: str, path: str, line_no: int) -> Box:
    """Parse one line of an object file into a box, or raise naming the line."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != len(FIELDS):
        raise ObjectFileError(
            path,
            line_no,
            f"expected 6 comma-separated numbers ({', '.join(FIELDS)}), got {len(parts)}",
        )
    values: list[float] = []
    for name, part in zip(FIELDS, parts, strict=True):
        try:
            value = float(part)
        except ValueError:
            raise ObjectFileError(path, line_no, f"{name} is not a number: {part!r}") from None
        if not math.isfinite(value):
            raise ObjectFileError(path, line_no, f"{name} must be finite, got {part!r}")
        values.append(value)
    lo, hi = vec3(values[:3]), vec3(values[3:])
    for axis, a, b in zip("xyz", lo, hi, strict=True):
        if not a < b:
            raise ObjectFileError(
                path, line_no, f"{axis}_min ({a:g}) must be less than {axis}_max ({b:g})"
            )
    return Box(lo, hi)


def read_object_file(path: str | Path) -> list[Box]:
    """Read every box of an object file (the seed's read_object_file)."""
    p = Path(path)
    try:
        text = read_text(p, limit=OBJECT_FILE_LIMIT)
    except FileNotFoundError:
        raise ObjectFileError(str(p), None, "object file not found") from None
    except UnreadableFile as exc:
        raise ObjectFileError(str(p), None, f"object file {exc}") from None
    boxes: list[Box] = []
    for line_no, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        boxes.append(parse_object_line(stripped, str(p), line_no))
    return boxes


def _number(v: float) -> str:
    # Shortest text that reads back to the same float; integers without ".0" as the seed wrote them.
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def format_object_line(box: Box) -> str:
    return ", ".join(_number(v) for v in (*box.min, *box.max))


def write_object_file(path: str | Path, boxes: Iterable[Box], *, overwrite: bool = False) -> Path:
    """Write boxes in the seed's format (the seed's write_object_file).

    Refuses to replace an existing file unless `overwrite` is set, so a user's own
    object file is never lost to a discovery run.
    """
    p = Path(path)
    if p.exists() and not overwrite:
        raise ObjectFileError(str(p), None, "file exists; refusing to overwrite it")
    p.parent.mkdir(parents=True, exist_ok=True)
    body = "".join(format_object_line(b) + "\n" for b in boxes)
    p.write_text(body, encoding="utf-8")
    return p
