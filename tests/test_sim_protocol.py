"""The wire: malformed requests, unknown methods, safe dispatch, binding, the CLI."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cosysairsim as airsim
import msgpack
import pytest

from sim_helpers import client, running, scene
from verifly.sim import Simulator, SimulatorError

pytestmark = pytest.mark.timeout(30)


def _rpc(sock: socket.socket, msgid: int, method: object, params: object) -> list:
    sock.sendall(msgpack.packb([0, msgid, method, params]))
    return _reply(sock)


def _reply(sock: socket.socket) -> list:
    unpacker = msgpack.Unpacker()
    while True:
        data = sock.recv(65536)
        assert data, "server closed the connection"
        unpacker.feed(data)
        for msg in unpacker:
            return msg


def _connect(sim: Simulator) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", sim.port), timeout=5)
    return s


def test_unknown_method_and_wrong_arg_count_get_errors() -> None:
    with running() as sim:
        with _connect(sim) as s:
            kind, msgid, error, result = _rpc(s, 1, "simFlyToTheMoon", [1, 2])
            assert (kind, msgid, result) == (1, 1, None)
            assert "simFlyToTheMoon" in error
            _, _, error, _ = _rpc(s, 2, "moveToPosition", [1.0])
            assert "moveToPosition" in error and "arguments" in error
            _, _, error, _ = _rpc(s, 3, "moveToPosition", "not-a-list")
            assert error
            _, _, error, _ = _rpc(s, 4, "simGetObjectPose", [{"not": "a name"}])
            assert error
            _, _, error, _ = _rpc(s, 5, 42, [])
            assert error
            # The same connection still works.
            assert _rpc(s, 6, "ping", []) == [1, 6, None, True]
        assert client(sim).ping() is True


def test_private_and_dunder_names_are_not_reachable() -> None:
    with running() as sim, _connect(sim) as s:
        for i, name in enumerate(
            ["_world", "__init__", "__class__", "_later", "__dict__", "stop", "schedule"]
        ):
            _, _, error, result = _rpc(s, i, name, [])
            assert result is None
            assert re.search(rf"could not find function '{re.escape(name)}'", error)


def test_garbage_bytes_close_only_that_connection() -> None:
    with running() as sim:
        c = client(sim)
        assert c.ping()
        with _connect(sim) as bad:
            bad.sendall(b"\xc1\xc1\xc1 this is not msgpack \x00\xff")
            bad.settimeout(5)
            assert bad.recv(100) == b""  # closed by the server
        with _connect(sim) as odd:  # valid msgpack, not an RPC message
            odd.sendall(msgpack.packb({"hello": "world"}))
            odd.settimeout(5)
            assert odd.recv(100) == b""
        with _connect(sim) as short:  # an RPC-shaped list with a bad type
            short.sendall(msgpack.packb([7, 9, "ping"]))
            kind, msgid, error, _ = _reply(short)
            assert (kind, msgid) == (1, 9) and error
        assert c.ping() is True
        c2 = client(sim)
        assert c2.ping() is True


def test_binds_loopback_and_refuses_other_hosts_without_permission() -> None:
    with pytest.raises(SimulatorError, match="allow_remote"):
        Simulator(scene(), host="0.0.0.0", port=0)
    with running() as sim:
        assert sim.host == "127.0.0.1"
        # Not reachable on the machine's other addresses (best effort: skip if none).
        try:
            other = socket.gethostbyname(socket.gethostname())
        except OSError:
            other = "127.0.0.1"
        if not other.startswith("127."):
            with pytest.raises(OSError):
                socket.create_connection((other, sim.port), timeout=1).close()


def test_port_in_use_is_a_simulator_error() -> None:
    with running() as sim, pytest.raises(SimulatorError, match="cannot listen"):
        Simulator(scene(), port=sim.port).start()


def test_stop_aborts_a_running_move() -> None:
    with running() as sim:
        c = client(sim)
        c.enableApiControl(True)
        f = c.moveToPositionAsync(500.0, 0.0, -3.0, 1.0)
        c.ping()
    # The server answered the pending move (False) before it went away: without that
    # answer `join` raises (connection closed) or waits until the test's time-out.
    f.join()
    assert f.result is False


def test_cli_serves_until_interrupted(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "verifly.cli.main",
            "sim",
            "demo",
            "--port",
            "0",
            "--clock-speed",
            "20",
            "--fault-sim-speed",
            "0.5",
            "--out",
            str(tmp_path),
        ],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        port = None
        lines = []
        deadline = time.monotonic() + 20
        while port is None and time.monotonic() < deadline:
            line = proc.stderr.readline()  # type: ignore[union-attr]
            if not line:
                break
            lines.append(line)
            m = re.search(r"on 127\.0\.0\.1:(\d+) ", line)
            if m:
                port = int(m.group(1))
        assert port, "".join(lines)
        c = airsim.MultirotorClient(ip="127.0.0.1", port=port, timeout_value=10)
        assert c.ping()
        c.enableApiControl(True)
        assert "TemplateCube_Rounded_0" in c.simListSceneObjects()
        stamps = [c.getMultirotorState().timestamp for _ in range(2)]
        assert all(isinstance(t, int) for t in stamps) and stamps[0] <= stamps[1]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        log = "".join(lines) + err
        assert "client connected" in log and "enableApiControl" in log
        assert (tmp_path / "trajectory.jsonl").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


def test_cli_refuses_remote_host_without_flag() -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "verifly.cli.main",
            "sim",
            "demo",
            "--host",
            "0.0.0.0",
            "--port",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert r.returncode != 0
    assert "--allow-remote" in r.stderr
