"""A simulator that fell behind catches up in chunks, serving requests between them.

A starved simulator thread that ran its whole backlog (seconds of simulated time) in
one tick would read the checker's stop only afterwards, and the drone would fly into
the wall. AirSim serves its API beside its
physics; so must the built-in simulator. Here the test holds the world's lock (the
simulator's thread waits on it, as a starved one would), sends `hover` on a raw
msgpack-rpc connection meanwhile, and lets go: the hover must take effect within a few
chunks of simulated time (two ticks each), not after the backlog.
"""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import msgpack
import pytest

from sim_helpers import client, ready, scene, sim_ns, wait_until
from verifly.sim.server import Simulator

pytestmark = pytest.mark.timeout(60)

CLOCK = 10.0
TICK = 0.005  # the simulator's tick (wall s), its default
STALL = 0.3  # wall s the simulator's thread is kept waiting: the cause, not a bound


def test_a_request_is_served_between_catch_up_chunks(tmp_path: Path) -> None:
    sim = Simulator(scene(clock_speed=CLOCK), port=0, out_dir=tmp_path, tick=TICK)
    with sim:
        c = client(sim)
        ready(c)
        c.moveToPositionAsync(500.0, 0.0, -3.0, 5.0)
        w = sim.world
        assert w is not None
        assert wait_until(lambda: sim_ns(sim) > 1_000_000_000, timeout=20.0)
        with socket.create_connection(("127.0.0.1", sim.port), timeout=10.0) as raw:
            with w.lock:  # the simulator's thread now waits, as a starved one would
                held_ns = w.clock.now_ns
                time.sleep(STALL / 6)  # its next tick is under way, waiting for the lock
                raw.sendall(msgpack.packb([0, 7, "hover", [""]]))
                time.sleep(STALL - STALL / 6)
            unpacker = msgpack.Unpacker()
            reply = None
            while reply is None:
                data = raw.recv(4096)
                assert data, "the simulator closed the connection"
                unpacker.feed(data)
                reply = next(iter(unpacker), None)
        assert reply[:3] == [1, 7, None], reply
    served = [
        json.loads(line)["ns"]
        for line in (tmp_path / "trajectory.jsonl").read_text().splitlines()
        if '"command": "hover"' in line
    ]
    assert served, "no hover in the trajectory"
    late = (served[0] - held_ns) / 1e9
    chunk = 2 * TICK * CLOCK  # simulated s per chunk (server.CHUNK_TICKS = 2 ticks)
    # Backlog owed by the stall: STALL * CLOCK = 3 s (the pacer keeps up to 1 s of it).
    print(f"\n[figure] hover served {late:.2f} simulated s after the stall began")
    assert late <= 6 * chunk, f"hover served {late:.2f} simulated s after the stall began"
