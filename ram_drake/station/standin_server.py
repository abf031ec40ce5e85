"""The stand-in robot's server process: franka-sim serving the libfranka protocol on the loopback only.

Run by ram_drake.station.standin (never imported by ram_drake: it runs in franka-sim's own
virtual environment, .venv-franka-sim, which has numpy 1.26 and no Drake):

    .venv-franka-sim/bin/python ram_drake/station/standin_server.py --mjcf models/panda/panda_arm_mujoco.xml

It simulates the given MJCF (the project's Panda, mesh-free, so nothing is downloaded) with MuJoCo at
1 kHz, serves the arm on HOST:PORT (TCP commands, UDP state) and the Franka Hand on HOST:1338, and
prints one line "READY" on stdout once a client can connect. Every socket it opens is bound to HOST
(127.0.0.1 by default), never to all interfaces. Communication-constraint and motion-limit
enforcement stay off (violations are only logged), so a loaded shared machine does not abort motions;
--enforce-motion-limits turns the motion limits on (a violation latches a reflex, as on the robot), for
tests of reflexes and their recovery.
With --record-torques FILE, the torque field of every command datagram that arrives is kept and
written to FILE (.npy, shape (N, 8): receipt time in s, then 7 torques in Nm) when the server stops,
for tests that check what reached the robot.
With --gripper-object-width W a virtual object W metres wide sits between the fingers (franka-sim's
scene holds nothing to grasp), so a grasp stops on it as on a real handle.
SIGTERM or SIGINT stops it cleanly, and so does the end of --parent-pid's process.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

READY = "READY"


def bind_datagram_sockets_to(host: str) -> None:
    """Make every IPv4 datagram socket this process creates bound to `host` from the start.

    franka-sim leaves its UDP sockets unbound (the kernel would bind them to all interfaces on the
    first send); binding them to the loopback keeps the stand-in unreachable from other machines.
    """
    base = socket.socket

    class LoopbackSocket(base):
        def __init__(self, family=-1, type=-1, proto=-1, fileno=None):  # noqa: A002 (socket's own names)
            super().__init__(family, type, proto, fileno)
            if fileno is None and self.family == socket.AF_INET and self.type == socket.SOCK_DGRAM:
                self.bind((host, 0))

    socket.socket = LoopbackSocket


def record_torques(server) -> list:
    """Keep the receipt time and torque field (tau_J_d, Nm) of every control command datagram.

    Hooked where franka-sim hands each parsed datagram to its motion-limit check, before anything
    acts on it: what is recorded is what arrived over the wire.
    """
    received: list = []
    absorb = server._absorb_within_motion_limits

    def recording_absorb(command, *args, **kwargs):
        received.append([time.monotonic(), *map(float, command["tau_J_d"])])
        return absorb(command, *args, **kwargs)

    server._absorb_within_motion_limits = recording_absorb
    return received


def stop_when_orphaned(parent_pid: int) -> None:
    """Interrupt the server (as SIGTERM would) once the process that started it has gone."""
    while os.getppid() == parent_pid:
        time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGTERM)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mjcf", type=Path, required=True, help="the arm's MuJoCo model (mesh-free)")
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (a loopback address)")
    parser.add_argument("--port", type=int, default=1337, help="libfranka's command port")
    parser.add_argument("--parent-pid", type=int, help="stop when this process is gone (no orphans)")
    parser.add_argument("--record-torques", type=Path, help="write received torque commands here (.npy)")
    parser.add_argument(
        "--gripper-object-width",
        type=float,
        help="a virtual object this wide (m) between the fingers, so grasps stop on it",
    )
    parser.add_argument(
        "--enforce-motion-limits",
        action="store_true",
        help="a command that breaks the robot's motion limits latches a reflex (default: only logged)",
    )
    args = parser.parse_args(argv)
    if not args.host.startswith("127."):
        parser.error(f"--host {args.host}: the stand-in serves on a loopback address only")
    if not args.mjcf.is_file():
        parser.error(f"--mjcf {args.mjcf}: no such file")

    logging.basicConfig(level=logging.WARNING, format="franka-sim %(levelname)s %(name)s: %(message)s")
    bind_datagram_sockets_to(args.host)
    from franka_sim import FrankaSimServer
    from franka_sim.mujoco_franka_sim import MujocoFrankaSim

    sim = MujocoFrankaSim(enable_vis=False, model_path=str(args.mjcf))
    server = FrankaSimServer(
        host=args.host,
        port=args.port,
        physics_sim=sim,
        enable_gripper=True,
        gripper_object_width=args.gripper_object_width,
        enforce_comm_constraints=False,
        enforce_motion_limits=args.enforce_motion_limits,
    )
    received = record_torques(server) if args.record_torques else None

    def stop(signum, frame) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)

    def announce_when_ready() -> None:
        while not (server.running and server.server_socket is not None and sim.running):
            time.sleep(0.01)
        print(READY, flush=True)

    threading.Thread(target=announce_when_ready, daemon=True).start()
    if args.parent_pid is not None:
        threading.Thread(target=stop_when_orphaned, args=(args.parent_pid,), daemon=True).start()
    try:
        server.start()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        if received is not None:
            import numpy as np

            np.save(args.record_torques, np.asarray(received, dtype=float).reshape(-1, 8))
    return 0


if __name__ == "__main__":
    sys.exit(main())
