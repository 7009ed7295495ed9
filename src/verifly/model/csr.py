"""CSR arrays of an MDP: their set-up from counts, and the UMB archive Storm reads them from.

Every explicit model (`verifly.model.explicit`: `grid`, `sparse` and the models built
on them) lays its states, choices and branches out the same way: the choices of state `s`
are `choice_start[s] .. choice_start[s+1]-1`, the branches of choice `c` are
`branch_start[c] .. branch_start[c+1]-1`. `starts(counts)` makes such an offset array.

Storm gets the arrays as a UMB archive: the binary model exchange format stormpy 2.0
reads (`build_model_from_umb`), whose files are the very CSR arrays, so writing it is a
streamed memory copy (to /dev/shm where there is one). Measured on 0.6 M and 8.4 M
choices: write + Storm's read about 60 ns per choice, against about 300 ns per entry for
`SparseMatrixBuilder.add_next_values`, which takes Python sequences (numpy arrays are
iterated element by element; lists cost tens of bytes per entry).
"""

from __future__ import annotations

import json
import os
import tarfile
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader

_CHUNK = 1 << 20  # elements converted per write: big arrays are streamed, never copied whole

Content = Iterator[np.ndarray] | bytes
Member = tuple[str, int, Content]  # (name in the archive, bytes, content)


def starts(counts: np.ndarray) -> np.ndarray:
    """CSR offsets (int64, one longer than `counts`): `[0, c0, c0+c1, ...]`."""
    out = np.zeros(np.size(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=out[1:])
    return out


# -- streamed contents ---------------------------------------------------------------------
def stream(array: np.ndarray, dtype: type) -> Iterator[np.ndarray]:
    """`array` as `dtype`, converted a chunk at a time."""
    for lo in range(0, array.size, _CHUNK):
        yield array[lo : lo + _CHUNK].astype(dtype)


def arange(n: int) -> Iterator[np.ndarray]:
    """0 .. n-1 as uint64, a chunk at a time (one branch per choice)."""
    for lo in range(0, n, _CHUNK):
        yield np.arange(lo, min(n, lo + _CHUNK), dtype=np.uint64)


def ones(n: int) -> Iterator[np.ndarray]:
    """n probabilities 1.0, a chunk at a time (deterministic choices)."""
    block = np.ones(min(n, _CHUNK), dtype=np.float64)
    for lo in range(0, n, _CHUNK):
        yield block[: min(n, lo + _CHUNK) - lo]


def bits(states: np.ndarray, n: int) -> np.ndarray:
    """A set of states as Storm's bit vector: 64-bit words, bit i%64 of word i//64."""
    words = np.zeros((n + 63) // 64, dtype=np.uint64)
    states = np.asarray(states, dtype=np.uint64)
    np.bitwise_or.at(words, states // np.uint64(64), np.uint64(1) << (states % np.uint64(64)))
    return words


# -- the archive ---------------------------------------------------------------------------
@dataclass(frozen=True)
class UmbModel:
    """What one UMB archive holds; array contents stream (see `stream`, `arange`, `ones`).

    `state_choices` None makes it a Markov chain (one choice per state, no players).
    `labels` name sets of states; `"init"` holds the initial state(s). `reward` (per
    choice) is written, and announced in the index, only when given.
    """

    states: int
    choices: int
    branches: int
    labels: Mapping[str, np.ndarray]
    state_choices: Content | None
    choice_branches: Content
    target: Content
    prob: Content
    reward: Content | None = None
    reward_name: str = "moves"

    def index(self) -> dict[str, object]:
        aps = {
            name: {"alias": name, "applies-to": ["states"], "type": {"size": 1, "type": "bool"}}
            for name in self.labels
            if name != "init"
        }
        annotations: dict[str, object] = {"aps": aps}
        if self.reward is not None:
            annotations["rewards"] = {
                self.reward_name: {
                    "alias": self.reward_name,
                    "applies-to": ["choices"],
                    "lower": 0,
                    "type": {"size": 64, "type": "double"},
                }
            }
        chain = self.state_choices is None
        return {
            "annotations": annotations,
            "file-data": {"tool": "verifly"},
            "format-revision": 0,
            "format-version": 1,
            "transition-system": {
                "#branch-actions": 0,
                "#branches": self.branches,
                "#choice-actions": 0,
                "#choices": self.choices,
                "#initial-states": 1,
                "#observations": 0,
                "#players": 0 if chain else 1,
                "#states": self.states,
                "branch-probability-type": {"size": 64, "type": "double"},
                "time": "discrete",
            },
        }

    def members(self) -> Iterator[Member]:
        n, c, b = self.states, self.choices, self.branches
        yield "index.json", 0, json.dumps(self.index()).encode()
        yield "state-is-initial.bin", 0, bits(self.labels["init"], n).tobytes()
        if self.state_choices is not None:
            yield "state-to-choices.bin", 8 * (n + 1), self.state_choices
        yield "choice-to-branches.bin", 8 * (c + 1), self.choice_branches
        yield "branch-to-target.bin", 8 * b, self.target
        yield "branch-to-probability.bin", 8 * b, self.prob
        for name, states in self.labels.items():
            if name != "init":
                yield f"annotations/aps/{name}/states/values.bin", 0, bits(states, n).tobytes()
        if self.reward is not None:
            yield (
                f"annotations/rewards/{self.reward_name}/choices/values.bin",
                8 * c,
                self.reward,
            )

    def write(self, path: Path) -> Path:
        return write_tar(path, self.members())

    def to_storm(self) -> stormpy.models.SparseModel:
        """The model as a stormpy sparse model, through a temporary archive."""
        with scratch_file() as path:
            return load_umb(self.write(path))


def write_tar(path: Path, members: Iterator[Member]) -> Path:
    """Write (name, bytes, content) members as an uncompressed tar, streaming arrays."""
    with open(path, "wb") as f:
        for name, size, content in members:
            info = tarfile.TarInfo(name)
            if isinstance(content, bytes):
                info.size = len(content)
                f.write(info.tobuf(tarfile.GNU_FORMAT))
                f.write(content)
            else:
                info.size = size
                f.write(info.tobuf(tarfile.GNU_FORMAT))
                written = 0
                for part in content:
                    f.write(np.ascontiguousarray(part).data.cast("B"))
                    written += part.nbytes
                if written != size:
                    raise AssertionError(f"{name}: wrote {written} bytes, announced {size}")
            f.write(b"\0" * (-info.size % tarfile.BLOCKSIZE))
        f.write(b"\0" * (2 * tarfile.BLOCKSIZE))
    return path


def _scratch_dir() -> str | None:
    shm = "/dev/shm"
    return shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None


@contextmanager
def scratch_file(suffix: str = ".umb") -> Iterator[Path]:
    """A temporary file name (in memory-backed /dev/shm where there is one), removed after."""
    fd, name = tempfile.mkstemp(prefix="verifly-", suffix=suffix, dir=_scratch_dir())
    os.close(fd)
    try:
        yield Path(name)
    finally:
        with suppress(FileNotFoundError):
            os.unlink(name)


def load_umb(path: Path) -> stormpy.models.SparseModel:
    """Storm's sparse model of a UMB archive (no valuations, no choice labels)."""
    import stormpy
    from stormpy.developer import storage

    options = storage.UmbImportOptions()
    options.build_state_valuations = False
    options.build_choice_labeling = False
    try:
        return stormpy.build_model_from_umb(str(path), options=options)
    except RuntimeError as exc:
        from verifly.errors import EngineError

        raise EngineError(f"Storm could not read the model archive: {exc}") from None
