"""`verifly sim SCENARIO`: serve the scenario's world over the AirSim API until Ctrl-C.

Connections and commands are logged (logger `verifly.sim`, info level); the trajectory of
every vehicle goes to `OUT/trajectory.jsonl` (see `verifly.sim.trajectory`).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

from verifly.cli import options
from verifly.cli.signals import STOP_SIGNALS
from verifly.errors import ExitCode, InputError, SimulatorError
from verifly.options import host, port, writable_folder
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.sim import DEFAULT_HOST, DEFAULT_PORT, Scene, Simulator
from verifly.sim.server import is_loopback

log = logging.getLogger("verifly.sim")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `sim` subcommand."""
    p = subparsers.add_parser(
        "sim",
        help="run the built-in AirSim-compatible simulator",
        description="Serve SCENARIO's world on the AirSim msgpack-rpc API until interrupted.",
    )
    options.add_scenario(p, "demo")
    p.add_argument(
        "--host",
        type=host,
        default=DEFAULT_HOST,
        help=f"address to bind (default {DEFAULT_HOST}; IPv4 only)",
    )
    p.add_argument(
        "--port",
        type=port,
        default=DEFAULT_PORT,
        help=f"port, 0 for any free one (default {DEFAULT_PORT})",
    )
    options.add_clock_speed(
        p, "simulated seconds per wall second (default: the scenario's sim.clock_speed)"
    )
    options.add_out(p, "output folder (trajectory, voxels; default sim-out)", Path("sim-out"))
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow binding a non-loopback address (the API has no authentication)",
    )
    p.add_argument(
        "--voxel-anywhere",
        action="store_true",
        help="let clients write simCreateVoxelGrid files to any path, replacing existing "
        "files (default: only new files inside --out)",
    )
    _add_fault_options(p)
    p.set_defaults(run=run)
    return p


def _add_fault_options(p: argparse.ArgumentParser) -> None:
    """The fault-injection options (`verifly.sim.faults`), in a group of their own."""
    faults = p.add_argument_group("fault injection (for testing failsafes)")
    faults.add_argument(
        "--fault-reply-drop",
        type=float,
        default=None,
        metavar="SHARE",
        help="drop this share of replies (0..1)",
    )
    faults.add_argument(
        "--fault-reply-delay",
        type=float,
        default=None,
        metavar="SECONDS",
        help="send replies this many wall seconds late",
    )
    faults.add_argument(
        "--fault-delay-share",
        type=float,
        default=None,
        metavar="SHARE",
        help="share of replies that are delayed (default all)",
    )
    faults.add_argument("--fault-seed", type=int, default=None, help="seed of the reply faults")
    faults.add_argument(
        "--fault-sim-speed",
        type=float,
        default=None,
        metavar="FRACTION",
        help="run the simulation at this fraction (0..1] of --clock-speed (a slow host)",
    )
    faults.add_argument(
        "--link-hover-after",
        type=float,
        default=None,
        metavar="SECONDS",
        help="vehicles hover when no request arrives for this long (simulated seconds)",
    )
    faults.add_argument(
        "--link-land-after",
        type=float,
        default=None,
        metavar="SECONDS",
        help="vehicles land when no request arrives for this long (simulated seconds)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the simulator in the foreground; Ctrl-C (or SIGTERM, SIGHUP) stops it with exit 0."""
    if not is_loopback(args.host):
        if not args.allow_remote:
            raise InputError(
                f"--host {args.host} is not loopback; the AirSim API has no authentication, "
                "add --allow-remote if you really want to serve it on the network"
            )
        print(
            f"verifly sim: WARNING: serving on {args.host} without authentication; anyone who "
            "can reach this port can fly the vehicles",
            file=sys.stderr,
        )
    if log.getEffectiveLevel() > logging.INFO:
        log.setLevel(logging.INFO)
    if not logging.getLogger().handlers:
        logging.basicConfig(format="%(asctime)s %(levelname)s %(name)s: %(message)s")

    scenario = load_scenario(resolve(args.scenario))
    writable_folder(args.out, "--out")
    scene = Scene.from_scenario(scenario)
    sim = Simulator(
        scene,
        host=args.host,
        port=args.port,
        clock_speed=args.clock_speed,
        out_dir=args.out,
        allow_remote=args.allow_remote,
        keep_samples=False,
        voxel_anywhere=args.voxel_anywhere,
    )
    try:
        sim.faults.set(
            reply_drop=args.fault_reply_drop,
            reply_delay=args.fault_reply_delay,
            delay_share=args.fault_delay_share,
            seed=args.fault_seed,
            link_hover_after=args.link_hover_after,
            link_land_after=args.link_land_after,
            sim_speed=args.fault_sim_speed,
        )
    except ValueError as exc:
        raise SimulatorError(f"fault options: {exc}") from None
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in STOP_SIGNALS:
            previous[sig] = signal.signal(sig, on_signal)
    try:
        sim.start()
        speed = scene.config.clock_speed if args.clock_speed is None else args.clock_speed
        print(
            f"verifly sim: {scenario.name} on {args.host}:{sim.port} (clock speed {speed:g}), "
            f"trajectory in {sim.trajectory_path}; Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        while not stop.wait(0.2):
            if not sim.running:
                raise SimulatorError("the simulator thread ended unexpectedly")
    finally:
        sim.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print("verifly sim: stopped", file=sys.stderr)
    return int(ExitCode.OK)
