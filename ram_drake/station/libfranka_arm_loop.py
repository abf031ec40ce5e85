"""The Panda's 1 kHz torque loop over libfranka, in a process of its own, and its link to the diagram.

The Drake diagram runs in Python at wall-clock rate (a few hundred Hz, with pauses while it plans);
libfranka wants a torque every millisecond. So the loop runs in its own process (no GIL shared with
the diagram) and the two exchange the newest state and the newest command through a small shared
memory block (an mmap'd file), each under a sequence counter so neither ever reads a half-written
record:

    diagram --(tau, wall-clock stamp)--> block --> loop: readOnce, choose, limit, writeOnce
    diagram <--(q, dq, tau_J, tau_ext, stamp)-- block <-- loop

Every cycle the loop sends the diagram's newest command, limited to tau_max and dtau_max (per the
robot's own cycle time). That command answers a state several milliseconds old (tens when the
diagram lags), and a stiff arm oscillates on such a delay, so the loop re-linearises it about the
freshest state: tau = tau_command + K_loop (q_reference - q) + D_loop (dq_reference - dq), where
(q_reference, dq_reference) is the state the diagram computed the command from and K_loop, D_loop
the joint impedance the controller renders. Between two commands the arm is held by a 1 kHz joint
impedance; over longer times the diagram's controller (joint or Cartesian, stiff or compliant)
decides, since the reference moves with every command. Measured on the stand-in at 600 Nm/rad with
the diagram lagging 20 ms: the hold error grew to 0.4 rad without this, stayed at 2 mm with it.
It brakes (joint damping only, the robot compensates gravity) instead when
no command has come yet, when the newest command is older than `command_timeout` (the diagram
stopped or stalled), or when a stop is requested; once the arm is still it ends the motion, and the
robot holds its pose. Reflexes (libfranka ControlException) are reported with the robot's error list;
a lost connection (libfranka's 1 s UDP timeout) is reported as such. The loop never recovers by
itself: `recover_robot` (the `ram-drake hardware recover` command) does, on request.

Only numpy and pylibfranka are imported here: no Drake.
"""

from __future__ import annotations

import argparse
import mmap
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ram_drake import panda
from ram_drake.station.safety import (
    FirstStateTimeout,
    ReflexError,
    RobotConnectionError,
    RobotFault,
    braking_torque,
    checked_torque,
    limited_torque,
)

N = panda.NUM_JOINTS

# Loop status (block field STATUS).
STARTING, RUNNING, BRAKING, STOPPED, FAULT = range(5)
# Why the loop brakes or stopped (block field REASON).
NO_REASON, CLOSE_REQUESTED, STOP_REQUESTED, STALE_COMMAND, REFLEX, CONNECTION = range(6)
REASON_TEXT = {
    CLOSE_REQUESTED: "the driver was closed",
    STOP_REQUESTED: "the driver requested a stop",
    STALE_COMMAND: "no fresh command from the diagram",
    REFLEX: "reflex",
    CONNECTION: "connection lost",
}

# The block: float64 slots, then a text area for the fault message.
_FIELDS = {
    "state_seq": 1,
    "status": 1,
    "reason": 1,
    "stop_request": 1,
    "q": N,
    "dq": N,
    "tau_J": N,
    "tau_ext": N,
    "tau_sent": N,
    "state_wall": 1,  # time.time() when the state was received
    "robot_time": 1,  # s, the robot's own clock
    "cycles": 1,
    "command_seq": 1,
    "tau_command": N,
    "q_reference": N,  # rad, the position the diagram computed the command from
    "dq_reference": N,  # rad/s, the velocity the diagram computed the command from
    "command_wall": 1,  # time.time() when the diagram wrote the command
}
_OFFSETS = {}
_size = 0
for _name, _count in _FIELDS.items():
    _OFFSETS[_name] = (_size, _count)
    _size += _count
TEXT_BYTES = 2048
BLOCK_BYTES = 8 * _size + TEXT_BYTES


@dataclass(frozen=True)
class ArmState:
    """One measured state of the arm, as the loop received it."""

    q: np.ndarray  # rad
    dq: np.ndarray  # rad/s
    tau_J: np.ndarray  # Nm, measured joint torques (gravity excluded, as libfranka reports them)
    tau_ext: np.ndarray  # Nm, estimated external torques, in libfranka's sign convention
    received_wall: float  # s, time.time() when the loop received it
    robot_time: float  # s, the robot's clock


@dataclass(frozen=True)
class Command:
    """The diagram's newest torque command and the state it was computed from."""

    tau: np.ndarray  # Nm
    q_reference: np.ndarray  # rad
    dq_reference: np.ndarray  # rad/s
    written_wall: float  # s, time.time() when the diagram wrote it


class SharedBlock:
    """The mmap'd record both processes read and write (see the module docstring)."""

    def __init__(self, path: Path, create: bool):
        self.path = Path(path)
        if create:
            with open(self.path, "wb") as f:
                f.write(b"\0" * BLOCK_BYTES)
        self._file = open(self.path, "r+b")  # noqa: SIM115 (kept open for the mmap's lifetime)
        self._map = mmap.mmap(self._file.fileno(), BLOCK_BYTES)
        self._values = np.ndarray((_size,), dtype=np.float64, buffer=self._map)

    def close(self) -> None:
        del self._values
        self._map.close()
        self._file.close()

    def _field(self, name: str) -> np.ndarray:
        start, count = _OFFSETS[name]
        return self._values[start : start + count]

    def get(self, name: str) -> float:
        return float(self._field(name)[0])

    def set(self, name: str, value: float) -> None:
        self._field(name)[0] = value

    def _write(self, seq: str, values: dict) -> None:
        counter = self._field(seq)
        counter[0] += 1  # odd: being written
        for name, value in values.items():
            self._field(name)[:] = value
        counter[0] += 1

    def _read(self, seq: str, names: tuple[str, ...]) -> dict:
        while True:
            before = self.get(seq)
            values = {name: self._field(name).copy() for name in names}
            if before % 2 == 0 and self.get(seq) == before:
                return values

    def write_state(self, state: ArmState, tau_sent: np.ndarray, cycles: int) -> None:
        self._write(
            "state_seq",
            {
                "q": state.q,
                "dq": state.dq,
                "tau_J": state.tau_J,
                "tau_ext": state.tau_ext,
                "tau_sent": tau_sent,
                "state_wall": state.received_wall,
                "robot_time": state.robot_time,
                "cycles": cycles,
            },
        )

    def read_state(self) -> ArmState | None:
        """The newest state, or None before the first one."""
        if self.get("state_seq") == 0:
            return None
        v = self._read("state_seq", ("q", "dq", "tau_J", "tau_ext", "state_wall", "robot_time"))
        return ArmState(
            v["q"], v["dq"], v["tau_J"], v["tau_ext"], float(v["state_wall"][0]), float(v["robot_time"][0])
        )

    def sent_torque(self) -> np.ndarray:
        return self._read("state_seq", ("tau_sent",))["tau_sent"]

    def write_command(
        self, tau: np.ndarray, q_reference: np.ndarray, dq_reference: np.ndarray, wall: float
    ) -> None:
        self._write(
            "command_seq",
            {
                "tau_command": tau,
                "q_reference": q_reference,
                "dq_reference": dq_reference,
                "command_wall": wall,
            },
        )

    def read_command(self) -> Command | None:
        if self.get("command_seq") == 0:
            return None
        v = self._read("command_seq", ("tau_command", "q_reference", "dq_reference", "command_wall"))
        return Command(v["tau_command"], v["q_reference"], v["dq_reference"], float(v["command_wall"][0]))

    def set_text(self, text: str) -> None:
        data = text.encode()[: TEXT_BYTES - 1]
        start = 8 * _size
        self._map[start : start + TEXT_BYTES] = data + b"\0" * (TEXT_BYTES - len(data))

    def text(self) -> str:
        start = 8 * _size
        return bytes(self._map[start : start + TEXT_BYTES]).split(b"\0", 1)[0].decode(errors="replace")


@dataclass(frozen=True)
class LoopSettings:
    """What the loop process is told on its command line (from the PandaLibfrankaDriver config)."""

    robot_ip: str
    command_timeout: float  # s: older commands make the loop brake
    brake_damping: np.ndarray  # Nm s/rad per joint
    loop_stiffness: np.ndarray  # Nm/rad per joint: the command re-linearised about the freshest state
    loop_damping: np.ndarray  # Nm s/rad per joint
    collision_torque: np.ndarray  # Nm per joint: the robot's collision reflex thresholds
    collision_force: np.ndarray  # N, Nm: Cartesian collision reflex thresholds
    still_velocity: float = 0.02  # rad/s: below this on every joint the braked arm counts as still
    brake_timeout: float = 2.0  # s: the motion ends after this long braking even if not still


def _arm_state(state, wall: float) -> ArmState:
    return ArmState(
        np.array(state.q),
        np.array(state.dq),
        np.array(state.tau_J),
        np.array(state.tau_ext_hat_filtered),
        wall,
        state.time.to_sec(),
    )


def error_names(errors) -> list[str]:
    """The names of the flags set in a libfranka Errors value (e.g. ['joint_velocity_violation'])."""
    text = str(errors).strip().strip("[]")
    return [name.strip().strip("\"'") for name in text.split(",") if name.strip().strip("\"'")]


def run_loop(block: SharedBlock, settings: LoopSettings) -> None:
    """Connect, stream torques until stopped, and leave the outcome in the block (never raises)."""
    import pylibfranka

    robot = None
    try:
        robot = pylibfranka.Robot(settings.robot_ip, pylibfranka.RealtimeConfig.kIgnore)
        force = settings.collision_force
        robot.set_collision_behavior(
            settings.collision_torque.tolist(),
            settings.collision_torque.tolist(),
            force.tolist(),
            force.tolist(),
        )
        control = robot.start_torque_control()
        _stream(block, control, settings, pylibfranka)
        reason = int(block.get("reason"))
        block.set_text(f"stopped: {REASON_TEXT.get(reason, 'closed')}")
        block.set("status", STOPPED)
    except pylibfranka.ControlException as error:
        errors = []
        if robot is not None:
            try:
                errors = error_names(robot.read_once().last_motion_errors)
            except Exception:  # noqa: BLE001 (the reflex is what gets reported)
                errors = []
        block.set("reason", REFLEX)
        block.set_text(f"{error}|{','.join(errors)}")
        block.set("status", FAULT)
    except (pylibfranka.NetworkException, pylibfranka.FrankaException, RuntimeError) as error:
        block.set("reason", CONNECTION)
        block.set_text(f"{type(error).__name__}: {error}")
        block.set("status", FAULT)
    finally:
        del robot  # closes the connection: an open Robot blocks the robot's next client


def _stream(block: SharedBlock, control, settings: LoopSettings, pylibfranka) -> None:
    parent = os.getppid()
    tau_sent = np.zeros(N)
    cycles = 0
    braking_since = None
    still_cycles = 0
    while True:
        raw, period = control.readOnce()
        now = time.time()
        state = _arm_state(raw, now)
        cycles += 1
        block.write_state(state, tau_sent, cycles)
        dt = max(period.to_sec(), 1e-3)

        reason = int(block.get("reason"))
        command = None
        if reason == NO_REASON:
            request = int(block.get("stop_request"))
            command = block.read_command()
            if request != NO_REASON:
                reason = request
            elif os.getppid() != parent:  # the diagram's process is gone
                reason = CLOSE_REQUESTED
            elif command is not None and now - command.written_wall > settings.command_timeout:
                reason = STALE_COMMAND
            if reason != NO_REASON:
                block.set("reason", reason)
        if reason == NO_REASON and command is not None:
            block.set("status", RUNNING)
            # The command answers a state milliseconds old: re-linearise it about the freshest one
            # (finite: ArmLoop.send checked it).
            tau = (
                command.tau
                + settings.loop_stiffness * (command.q_reference - state.q)
                + settings.loop_damping * (command.dq_reference - state.dq)
            )
        else:
            if reason != NO_REASON and braking_since is None:
                braking_since = now
                block.set("status", BRAKING)
            tau = braking_torque(state.dq, settings.brake_damping)  # also before the first command

        tau_sent = limited_torque(tau, tau_sent, dt)
        finished = False
        if braking_since is not None:
            still_cycles = still_cycles + 1 if np.all(np.abs(state.dq) < settings.still_velocity) else 0
            finished = still_cycles >= 20 or now - braking_since > settings.brake_timeout
        torques = pylibfranka.Torques(tau_sent.tolist())
        torques.motion_finished = finished
        control.writeOnce(torques)
        if finished:
            return


def fault_from_block(block: SharedBlock, robot_ip: str) -> RobotFault | None:
    """The typed error the loop left in the block, if it stopped on a fault."""
    if int(block.get("status")) != FAULT:
        return None
    text = block.text()
    if int(block.get("reason")) == REFLEX:
        message, _, errors = text.partition("|")
        return ReflexError(
            f"the Panda at {robot_ip} stopped itself: {message}", [e for e in errors.split(",") if e]
        )
    return RobotConnectionError(f"the Panda at {robot_ip}: {text}")


class ArmLoop:
    """The diagram's end of the loop: starts the loop process, exchanges state and commands with it.

    start() returns the first measured state, or raises FirstStateTimeout (nothing within
    `first_state_timeout`) or the loop's own fault (e.g. RobotConnectionError: connection refused).
    close() stops the arm (brake, end the motion), ends the process and releases the block; it is
    safe to call more than once and from a fault.
    """

    def __init__(self, settings: LoopSettings, first_state_timeout: float):
        self.settings = settings
        self.first_state_timeout = first_state_timeout
        self._block: SharedBlock | None = None
        self._process: subprocess.Popen | None = None
        self._directory: tempfile.TemporaryDirectory | None = None

    @property
    def block(self) -> SharedBlock:
        if self._block is None:
            raise RobotConnectionError(f"the Panda at {self.settings.robot_ip}: the driver is not started")
        return self._block

    def start(self) -> ArmState:
        self._directory = tempfile.TemporaryDirectory(prefix="ram_drake_libfranka_", dir=_shared_memory_dir())
        path = Path(self._directory.name) / "block"
        self._block = SharedBlock(path, create=True)
        s = self.settings
        command = [
            sys.executable,
            "-m",
            "ram_drake.station.libfranka_arm_loop",
            "--block",
            str(path),
            "--robot-ip",
            s.robot_ip,
            "--command-timeout",
            _text(s.command_timeout),
            "--brake-damping",
            _text(s.brake_damping),
            "--loop-stiffness",
            _text(s.loop_stiffness),
            "--loop-damping",
            _text(s.loop_damping),
            "--collision-torque",
            _text(s.collision_torque),
            "--collision-force",
            _text(s.collision_force),
        ]
        repo = str(Path(__file__).resolve().parents[2])
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, [repo, os.environ.get("PYTHONPATH")])),
        }
        self._process = subprocess.Popen(command, stdin=subprocess.DEVNULL, env=env)
        deadline = time.monotonic() + self.first_state_timeout
        while True:
            state = self._block.read_state()
            if state is not None:
                return state
            fault = self.fault()
            if fault is not None:
                self.close()
                raise fault
            if self._process.poll() is not None:
                code = self._process.returncode
                self.close()
                raise RobotConnectionError(
                    f"the Panda at {s.robot_ip}: the libfranka loop exited (status {code})"
                )
            if time.monotonic() > deadline:
                self.close()
                raise FirstStateTimeout(
                    f"no state from the Panda at {s.robot_ip} within {self.first_state_timeout:.1f} s: "
                    "is the robot on, FCI activated in Desk, the brakes open, and the address right?"
                )
            time.sleep(0.005)

    def latest(self) -> ArmState:
        state = self.block.read_state()
        if state is None:
            raise RobotConnectionError(f"the Panda at {self.settings.robot_ip}: no state yet")
        return state

    def send(self, tau: np.ndarray, q_reference: np.ndarray, dq_reference: np.ndarray) -> None:
        """Hand a torque command (Nm) to the loop, with the state (rad, rad/s) it was computed from."""
        self.block.write_command(checked_torque(tau), q_reference, dq_reference, time.time())

    def request_stop(self) -> None:
        if self._block is not None and self._block.get("stop_request") == NO_REASON:
            self._block.set("stop_request", STOP_REQUESTED)

    def fault(self) -> RobotFault | None:
        return fault_from_block(self.block, self.settings.robot_ip) if self._block is not None else None

    def stopped(self) -> str | None:
        """Why the loop has stopped commanding the arm (braking or stopped), or None while it runs."""
        if self._block is None or int(self._block.get("status")) not in (BRAKING, STOPPED, FAULT):
            return None
        return REASON_TEXT.get(int(self._block.get("reason")), "stopped")

    def close(self, timeout: float = 5.0) -> None:
        process, self._process = self._process, None
        if process is not None:
            if self._block is not None and self._block.get("stop_request") == NO_REASON:
                self._block.set("stop_request", CLOSE_REQUESTED)
            try:
                process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=timeout)
        if self._block is not None:
            self._block.close()
            self._block = None
        if self._directory is not None:
            self._directory.cleanup()
            self._directory = None


def _shared_memory_dir() -> str | None:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


def recover_robot(robot_ip: str) -> list[str]:
    """Clear the robot's errors after a reflex (libfranka's automatic error recovery).

    Returns the error flags that were set before. Explicit by design: no driver recovers by itself.
    """
    import pylibfranka

    robot = None
    try:
        robot = pylibfranka.Robot(robot_ip, pylibfranka.RealtimeConfig.kIgnore)
        errors = error_names(robot.read_once().current_errors) + error_names(
            robot.read_once().last_motion_errors
        )
        robot.automatic_error_recovery()
    except pylibfranka.ControlException as error:
        raise ReflexError(f"the Panda at {robot_ip} could not recover: {error}", []) from None
    except (pylibfranka.NetworkException, RuntimeError) as error:
        raise RobotConnectionError(f"the Panda at {robot_ip}: {error}") from None
    finally:
        robot = None  # noqa: F841 (closes the connection)
    return sorted(set(errors))


def _text(values) -> str:
    return ",".join(str(float(v)) for v in np.atleast_1d(values))


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split(",")])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--block", type=Path, required=True)
    parser.add_argument("--robot-ip", required=True)
    parser.add_argument("--command-timeout", type=float, required=True)
    parser.add_argument("--brake-damping", type=_floats, required=True)
    parser.add_argument("--loop-stiffness", type=_floats, required=True)
    parser.add_argument("--loop-damping", type=_floats, required=True)
    parser.add_argument("--collision-torque", type=_floats, required=True)
    parser.add_argument("--collision-force", type=_floats, required=True)
    args = parser.parse_args(argv)
    block = SharedBlock(args.block, create=False)
    try:
        run_loop(
            block,
            LoopSettings(
                args.robot_ip,
                args.command_timeout,
                args.brake_damping,
                args.loop_stiffness,
                args.loop_damping,
                args.collision_torque,
                args.collision_force,
            ),
        )
    finally:
        block.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
