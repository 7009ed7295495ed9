"""Hostile clients of `verifly sim`: huge frames, voxel-grid paths.

The simulator runs as the real command in a subprocess on loopback; the hostile client
is a raw socket, the well-behaved one the real cosysairsim client.
"""

from __future__ import annotations

import re
import signal
import socket
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cosysairsim as airsim
import msgpack
import pytest

from hostile_helpers import Spawned

MiB = 1024 * 1024


@contextmanager
def sim_process(out: Path, *extra: str) -> Iterator[tuple[Spawned, int]]:
    sim = Spawned("sim", "demo", "--port", "0", "--out", str(out), *extra)
    try:
        line = sim.wait_line(r"on 127\.0\.0\.1:\d+", timeout=60)
        port = int(re.search(r"127\.0\.0\.1:(\d+)", line).group(1))  # type: ignore[union-attr]
        yield sim, port
    finally:
        if sim.proc.poll() is None:
            sim.signal(signal.SIGINT)
        try:
            code, _out, _err = sim.finish(timeout=30)
        finally:
            sim.kill()
    assert code == 0, sim.lines[-20:]


def client(port: int) -> airsim.MultirotorClient:
    return airsim.MultirotorClient(ip="127.0.0.1", port=port, timeout_value=15)


def test_a_frame_over_the_cap_closes_only_that_connection(tmp_path: Path) -> None:
    with sim_process(tmp_path / "out") as (sim, port):
        hostile = socket.create_connection(("127.0.0.1", port), timeout=10)
        # A request [type, id, method, [one 110 MiB bin]]: its header, then the bytes.
        frame = b"\x94" + msgpack.packb(0) + msgpack.packb(1) + msgpack.packb("ping")
        frame += b"\x91\xc6" + struct.pack(">I", 110 * MiB)
        sent = 0
        closed = False
        try:
            hostile.sendall(frame)
            chunk = b"\0" * MiB
            while sent < 110 * MiB:
                hostile.sendall(chunk)
                sent += len(chunk)
        except (BrokenPipeError, ConnectionResetError):
            closed = True
        except TimeoutError:
            pass  # the server stopped reading; whether it closed is asked below
        if not closed:
            try:
                closed = hostile.recv(1) == b""
            except ConnectionResetError:
                closed = True
            except TimeoutError:
                closed = False
        hostile.close()
        assert closed, f"the server kept the connection open after {sent / MiB:.0f} MiB"
        sim.wait_line(r"closing connection from 127\.0\.0\.1:\d+: a request of more than", 30)
        # The server still serves a real client, and a second one after it.
        for _ in range(2):
            c = client(port)
            assert c.ping()
            state = c.getMultirotorState()
            assert state.kinematics_estimated.position.z_val == pytest.approx(0.0, abs=1e-6)


def test_voxel_grid_paths_are_confined_to_the_run_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    outside = tmp_path / "escape.binvox"
    mine = out / "mine.binvox"
    out.mkdir()
    mine.write_bytes(b"the user's own file")
    (out / "link.binvox").symlink_to(outside)
    origin = airsim.Vector3r(0, 0, 0)
    with sim_process(out) as (_sim, port):
        c = client(port)
        for name in ("../escape.binvox", str(outside), "link.binvox", str(out)):
            with pytest.raises(Exception, match="outside the output directory|exists"):
                c.simCreateVoxelGrid(origin, 2, 2, 2, 1.0, name)
        assert not outside.exists()
        with pytest.raises(Exception, match="exists and was not written by this simulator"):
            c.simCreateVoxelGrid(origin, 2, 2, 2, 1.0, "mine.binvox")
        assert mine.read_bytes() == b"the user's own file"
        # A new file inside is written, and rewritten: it is the simulator's own.
        assert c.simCreateVoxelGrid(origin, 2, 2, 2, 1.0, "grid.binvox")
        first = (out / "grid.binvox").read_bytes()
        assert first.startswith(b"#binvox 1\n")
        assert c.simCreateVoxelGrid(origin, 4, 4, 4, 1.0, str(out / "grid.binvox"))
        assert (out / "grid.binvox").read_bytes() != first
    assert not outside.exists()


def test_voxel_anywhere_is_the_explicit_way_out(tmp_path: Path) -> None:
    out = tmp_path / "out"
    elsewhere = tmp_path / "elsewhere.binvox"
    elsewhere.write_bytes(b"old")
    with sim_process(out, "--voxel-anywhere") as (_sim, port):
        c = client(port)
        assert c.simCreateVoxelGrid(airsim.Vector3r(0, 0, 0), 2, 2, 2, 1.0, str(elsewhere))
    assert elsewhere.read_bytes().startswith(b"#binvox 1\n")
