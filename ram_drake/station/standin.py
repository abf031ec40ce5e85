"""The stand-in robot: franka-sim serving the libfranka protocol on 127.0.0.1 from the project's Panda.

    with StandinRobot() as robot:          # starts the server, waits until it accepts clients
        ...                                # connect libfranka (or the station) to robot.host
    # stopped (SIGTERM, then SIGKILL after a timeout); nothing is left running

franka-sim runs in its own virtual environment (.venv-franka-sim, made by scripts/setup; it pins
numpy 1.26), as a child process running ram_drake/station/standin_server.py on the mesh-free MJCF
generated from ram_drake/panda.py (models/panda/panda_arm_mujoco.xml). It serves one robot on the fixed
libfranka port 1337 (and the hand on 1338): one stand-in at a time. A libfranka Robot that is not
closed blocks the next connection, so every client must be closed before the next one connects.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SERVER_SCRIPT = Path(__file__).with_name("standin_server.py")
MJCF = REPO / "models" / "panda" / "panda_arm_mujoco.xml"
STANDIN_VENV = REPO / ".venv-franka-sim"
PYTHON_VARIABLE = "RAM_DRAKE_FRANKA_SIM_PYTHON"  # overrides the stand-in's interpreter
HOST = "127.0.0.1"
ARM_PORT = 1337  # libfranka's fixed command port
HAND_PORT = 1338  # libfranka's fixed gripper port


class StandinError(RuntimeError):
    """The stand-in robot could not be started or stopped; the message says why."""


def standin_python() -> Path:
    """The interpreter of franka-sim's own environment (scripts/setup makes it)."""
    python = Path(os.environ.get(PYTHON_VARIABLE, STANDIN_VENV / "bin" / "python"))
    if not python.exists():
        raise StandinError(
            f"the stand-in robot's environment is missing ({python}): run `bash scripts/setup`, "
            f"or point {PYTHON_VARIABLE} at a Python with franka-sim installed"
        )
    return python


def port_in_use(port: int, host: str = HOST) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError:
            return True
    return False


class StandinRobot:
    """franka-sim as a child process, serving the project's Panda on 127.0.0.1:1337.

    start() returns once the server accepts clients (or raises StandinError within
    `start_timeout`); stop() ends it within `stop_timeout` (SIGTERM, then SIGKILL). kill(),
    pause() and resume() exist for fault tests: a server that dies, or one whose state goes stale.
    With record_torques=PATH the server writes every torque command it received to PATH (.npy)
    when it stops. With gripper_object_width=W a grasp stops on a virtual object W metres wide. With
    enforce_motion_limits=True a command that breaks the robot's motion limits (e.g. a torque rate
    above 1000 Nm/s) latches a reflex, as on the robot; by default violations are only logged.
    """

    host = HOST

    def __init__(
        self,
        start_timeout: float = 60.0,
        stop_timeout: float = 10.0,
        record_torques: str | Path | None = None,
        log_path: str | Path | None = None,
        gripper_object_width: float | None = None,
        enforce_motion_limits: bool = False,
    ):
        self.start_timeout = start_timeout
        self.stop_timeout = stop_timeout
        self.record_torques = Path(record_torques) if record_torques is not None else None
        self.log_path = Path(log_path) if log_path is not None else None
        self.gripper_object_width = gripper_object_width
        self.enforce_motion_limits = enforce_motion_limits
        self._process: subprocess.Popen | None = None
        self._log = None

    def __enter__(self) -> StandinRobot:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._process is not None and self._process.poll() is None

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    def start(self) -> None:
        if self.running:
            return
        for port in (ARM_PORT, HAND_PORT):
            if port_in_use(port):
                raise StandinError(
                    f"port {port} on {HOST} is taken (another stand-in robot or libfranka server is "
                    "running); stop it first: there can be only one"
                )
        command = [
            str(standin_python()),
            str(SERVER_SCRIPT),
            "--mjcf",
            str(MJCF),
            "--host",
            HOST,
            "--parent-pid",
            str(os.getpid()),
        ]
        if self.record_torques is not None:
            command += ["--record-torques", str(self.record_torques)]
        if self.gripper_object_width is not None:
            command += ["--gripper-object-width", repr(self.gripper_object_width)]
        if self.enforce_motion_limits:
            command.append("--enforce-motion-limits")
        self._log = open(self.log_path, "w") if self.log_path is not None else subprocess.DEVNULL  # noqa: SIM115
        self._process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        deadline = time.monotonic() + self.start_timeout
        while True:
            remaining = deadline - time.monotonic()
            if self._process.poll() is not None:
                code = self._process.returncode
                self._close_log()
                raise StandinError(f"the stand-in robot exited during start-up (exit status {code})")
            if remaining <= 0:
                self.stop()
                raise StandinError(
                    f"the stand-in robot did not become ready within {self.start_timeout:.0f} s"
                )
            ready, _, _ = select.select([self._process.stdout], [], [], min(remaining, 0.5))
            if ready and self._process.stdout.readline().strip() == "READY":
                return

    def stop(self) -> None:
        """End the server (and wait for it); a no-op when it is not running."""
        process, self._process = self._process, None
        if process is None:
            return
        if process.poll() is None:
            process.send_signal(signal.SIGCONT)  # a paused server must run to handle SIGTERM
            process.terminate()
            try:
                process.wait(timeout=self.stop_timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=self.stop_timeout)
        if process.stdout is not None:
            process.stdout.close()
        self._close_log()

    def kill(self) -> None:
        """The server dies at once (SIGKILL), as a robot whose controller loses power."""
        if self._process is not None:
            self._process.kill()
            self._process.wait(timeout=self.stop_timeout)
        self.stop()

    def pause(self) -> None:
        """Freeze the server (SIGSTOP): no state is sent, no command handled, until resume()."""
        if self.running:
            self._process.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        if self.running:
            self._process.send_signal(signal.SIGCONT)

    def recorded_torques(self) -> np.ndarray:
        """The torque commands the server received, once it has stopped: (N, 8), each row the receipt
        time (s, monotonic) and the 7 torques (Nm)."""
        if self.running:
            raise StandinError("the stand-in robot writes its record when it stops: call stop() first")
        if self.record_torques is None or not self.record_torques.exists():
            raise StandinError("the stand-in robot was not started with record_torques, or wrote nothing")
        return np.load(self.record_torques)

    def _close_log(self) -> None:
        if self._log not in (None, subprocess.DEVNULL):
            self._log.close()
        self._log = None
