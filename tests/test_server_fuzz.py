"""Hostile requests to the simulator: fuzzed msgpack, wrong argument counts and types,
many clients at once. Every request gets an answer (a result or an RPC error) and the
server keeps serving; the figures are printed (`pytest -s`)."""

from __future__ import annotations

import socket
import threading

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_helpers import running, scene
from verifly.sim.api import API_METHODS
from verifly.simclient import AirSimClient

pytestmark = pytest.mark.timeout(120)

# Calls that answer when a flight ends, or write files: sent, but no prompt answer owed.
LATER = tuple(m for m in API_METHODS if m.startswith(("move", "takeoff", "land", "hover", "go")))
SKIP = tuple(m for m in API_METHODS if "Voxel" in m or m in ("simPause", "reset"))
CALLABLE = [m for m in API_METHODS if m not in SKIP]

values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats(allow_nan=True)
    | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=8,
)
requests = st.tuples(
    st.sampled_from(CALLABLE) | st.text(max_size=12),
    st.lists(values, max_size=12) | values,
)

COUNT = {"requests": 0, "answered": 0, "crashes": 0}


def _read_one(sock: socket.socket, unpacker: msgpack.Unpacker) -> object:
    while True:
        for msg in unpacker:
            return msg
        data = sock.recv(65536)
        if not data:
            return None
        unpacker.feed(data)


@pytest.fixture(scope="module")
def sim():
    with running(scene(clock_speed=50)) as s:
        yield s


def alive(sim) -> bool:
    with AirSimClient("127.0.0.1", sim.port, rpc_timeout=3.0) as c:
        return c.ping()


@settings(max_examples=150)
@given(reqs=st.lists(requests, min_size=1, max_size=8))
def test_fuzzed_requests_get_answers_and_the_server_keeps_serving(sim, reqs) -> None:
    with socket.create_connection(("127.0.0.1", sim.port), timeout=3) as sock:
        unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
        owed = set()
        for i, (method, params) in enumerate(reqs):
            COUNT["requests"] += 1
            sock.sendall(msgpack.packb([0, i, method, params], use_bin_type=True))
            if method not in LATER:
                owed.add(i)
        while owed:
            msg = _read_one(sock, unpacker)
            assert isinstance(msg, list) and len(msg) == 4 and msg[0] == 1, msg
            if msg[1] in owed:
                owed.discard(msg[1])
                COUNT["answered"] += 1
    if not sim.running or not alive(sim):
        COUNT["crashes"] += 1
    assert sim.running and alive(sim)


@settings(max_examples=80)
@given(blob=st.binary(min_size=1, max_size=200))
def test_random_bytes_close_at_most_that_connection(sim, blob) -> None:
    COUNT["requests"] += 1
    with socket.create_connection(("127.0.0.1", sim.port), timeout=3) as sock:
        sock.sendall(blob)
    if not sim.running or not alive(sim):
        COUNT["crashes"] += 1
    assert sim.running and alive(sim)


def test_many_clients_at_once_all_answered(sim) -> None:
    errors: list[str] = []
    answered = [0]
    lock = threading.Lock()

    def client(k: int) -> None:
        try:
            with AirSimClient("127.0.0.1", sim.port, rpc_timeout=10.0) as c:
                for _ in range(10):
                    assert c.ping()
                    try:
                        c.call("getMultirotorState", 1, 2, 3)
                    except Exception as exc:  # the wrong count is an RPC error
                        assert "invalid number of arguments" in str(exc) or "rpclib" in str(exc)
                    with lock:
                        answered[0] += 2
        except Exception as exc:
            errors.append(f"{k}: {exc}")

    threads = [threading.Thread(target=client, args=(k,)) for k in range(32)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors, errors[:3]
    assert answered[0] == 32 * 10 * 2
    assert not any(t.is_alive() for t in threads)
    COUNT["requests"] += answered[0]
    print(
        f"\n[figure] simulator fuzz: requests tried {COUNT['requests']}, answered promptly "
        f"{COUNT['answered']} (+{answered[0]} from 32 clients at once), crashes {COUNT['crashes']}"
    )
    assert COUNT["crashes"] == 0
    assert alive(sim)
