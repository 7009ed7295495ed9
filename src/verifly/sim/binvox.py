"""binvox files as AirSim's `simCreateVoxelGrid` writes them, and a reader for them.

AirSim (WorldSimApi::createVoxelGrid) deviates from the binvox reference layout, and this
module follows AirSim, because the files the controller reads may come from real AirSim:

- header `dim nx nz ny` (Unreal's z, which points up, second), `translate -X/2 -Y/2 -Z/2`
  (the grid's size in metres), `scale 1/X`;
- data run-length encoded as (value, count) byte pairs, count 1..255, with flat index
  `i + nx * (k + nz * j)`: x fastest, then z (up), then y.

`read_binvox` undoes that layout and returns occupancy indexed `[i, j, k]` = (x, y, z-up).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from verifly.sim.errors import SimulatorError
from verifly.triples import index3, vec3


def _flatten(occupancy: np.ndarray) -> np.ndarray:
    # (nx, ny, nz)[i, j, k] -> flat i + nx*(k + nz*j): order axes as (j, k, i), C-flatten.
    return np.ascontiguousarray(np.transpose(occupancy, (1, 2, 0))).reshape(-1)


def _rle(flat: np.ndarray) -> bytes:
    out = bytearray()
    if flat.size == 0:
        return bytes(out)
    change = np.nonzero(flat[1:] != flat[:-1])[0] + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [flat.size]))
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        value = 1 if flat[s] else 0
        n = e - s
        while n > 0:
            k = min(n, 255)
            out += bytes((value, k))
            n -= k
    return bytes(out)


def write_binvox(
    path: str | Path, occupancy: np.ndarray, size_m: tuple[float, float, float]
) -> None:
    """Write `occupancy` (bool, shaped (nx, ny, nz), z up) with AirSim's header for a grid
    of `size_m` metres."""
    Path(path).write_bytes(binvox_bytes(occupancy, size_m))


def binvox_bytes(occupancy: np.ndarray, size_m: tuple[float, float, float]) -> bytes:
    """The bytes `write_binvox` writes, for a caller that opens the file itself."""
    occ = np.asarray(occupancy, dtype=bool)
    if occ.ndim != 3:
        raise ValueError("occupancy must be a 3-D array")
    nx, ny, nz = occ.shape
    sx, sy, sz = size_m
    header = (
        "#binvox 1\n"
        f"dim {nx} {nz} {ny}\n"
        f"translate {-sx * 0.5:g} {-sy * 0.5:g} {-sz * 0.5:g}\n"
        f"scale {1.0 / sx if sx else 0.0:g}\n"
        "data\n"
    )
    return header.encode("ascii") + _rle(_flatten(occ))


def read_binvox(
    path: str | Path,
) -> tuple[tuple[int, int, int], tuple[float, float, float], float, np.ndarray]:
    """Read an AirSim voxel grid: `(dims, translate, scale, occupancy)`.

    `dims` and `translate`, `scale` are the header as written (`dims` is `(nx, nz, ny)`);
    `occupancy` is a bool array shaped `(nx, ny, nz)`, indexed `[i, j, k]` along x, y and
    z-up, cell (i, j, k) centred at `centre + ((i - nx//2) r, (j - ny//2) r, (k - nz//2) r)`
    in Unreal axes (NED z = -that). Raises `SimulatorError` on a malformed file.
    """
    data = Path(path).read_bytes()
    dims: tuple[int, int, int] | None = None
    translate = (0.0, 0.0, 0.0)
    scale = 1.0
    pos = 0
    first = True
    try:
        while True:
            end = data.index(b"\n", pos)
            line = data[pos:end].decode("ascii").strip()
            pos = end + 1
            if first:
                if not line.startswith("#binvox"):
                    raise ValueError("not a binvox file (no '#binvox' header)")
                first = False
                continue
            if line == "data":
                break
            key, _, rest = line.partition(" ")
            parts = rest.split()
            if key == "dim":
                d = [int(v) for v in parts]
                if len(d) != 3 or min(d) < 0:
                    raise ValueError(f"bad dim line {line!r}")
                dims = index3(d)
            elif key == "translate":
                t = [float(v) for v in parts]
                if len(t) != 3:
                    raise ValueError(f"bad translate line {line!r}")
                translate = vec3(t)
            elif key == "scale":
                scale = float(parts[0])
        if dims is None:
            raise ValueError("no dim line")
        nx, nz, ny = dims
        total = nx * ny * nz
        pairs = np.frombuffer(data[pos:], dtype=np.uint8)
        if pairs.size % 2:
            raise ValueError("odd number of run-length bytes")
        values = pairs[0::2].astype(bool)
        counts = pairs[1::2].astype(np.int64)
        flat = np.repeat(values, counts)
        if flat.size != total:
            raise ValueError(f"data holds {flat.size} voxels, header says {total}")
    except (ValueError, UnicodeDecodeError, IndexError) as exc:
        raise SimulatorError(f"{path}: {exc}") from None
    occupancy = np.transpose(flat.reshape(ny, nz, nx), (2, 0, 1))
    return dims, translate, scale, np.ascontiguousarray(occupancy)
