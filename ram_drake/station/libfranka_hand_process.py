"""The Franka Hand's libfranka client, in a process of its own.

pylibfranka's Gripper.read_once holds Python's GIL while it waits for a state: in the diagram's
process a hand that stops answering would freeze the whole diagram (and its watchdogs) for
libfranka's 1 s timeout. So the gripper client lives in a child process: it reads the width
continuously into shared values and carries out the newest (width, force) target (move to open,
grasp with the force limit to close), in two threads. Only the standard library and pylibfranka here.
"""

from __future__ import annotations

import multiprocessing
import threading
import time

HAND_OPENING_MAX = 0.08  # m
TARGET_TOLERANCE = 0.001  # m


def serve_hand(address: str, speed: float, homing: bool, shared, targets, closing, failures) -> None:
    """The child's body. shared: Array('d', [width m, wall time s, status]), status 1 once running,
    -1 after a failure (its message is put on `failures`); targets: a Connection delivering
    (width m, force N); closing: an Event the parent sets to end the child."""
    import pylibfranka

    try:
        gripper = pylibfranka.Gripper(address)
        if homing:
            gripper.homing()
        state = gripper.read_once()
    except Exception as error:  # noqa: BLE001 (reported to the parent)
        _fail(shared, failures, error)
        return
    with shared.get_lock():
        shared[0], shared[1], shared[2] = float(state.width), time.time(), 1.0
    target = {"value": None, "done": None}
    changed = threading.Condition()

    def receive() -> None:
        while not closing.is_set():
            if targets.poll(0.05):
                value = targets.recv()
                with changed:
                    target["value"] = value
                    changed.notify_all()
        with changed:
            changed.notify_all()

    def command() -> None:
        while True:
            with changed:
                while not closing.is_set() and (target["value"] is None or target["value"] == target["done"]):
                    changed.wait(0.1)
                if closing.is_set():
                    return
                width, force = value = target["value"]
            current = shared[0]
            try:
                if width < current - TARGET_TOLERANCE:
                    # Closing: a grasp of any object between the target and fully open counts.
                    gripper.grasp(width, speed, force, 0.005, HAND_OPENING_MAX)
                else:
                    gripper.move(width, speed)
            except Exception as error:  # noqa: BLE001
                if not closing.is_set():
                    _fail(shared, failures, error)
                return
            with changed:
                target["done"] = value

    threads = [threading.Thread(target=receive, daemon=True), threading.Thread(target=command, daemon=True)]
    for thread in threads:
        thread.start()
    while not closing.is_set():
        try:
            state = gripper.read_once()
        except Exception as error:  # noqa: BLE001
            _fail(shared, failures, error)
            break
        with shared.get_lock():
            shared[0], shared[1] = float(state.width), time.time()
        time.sleep(0.01)
    closing.set()
    try:
        gripper.stop()
    except Exception:  # noqa: BLE001 (closing: nothing left to stop)
        pass
    for thread in threads:
        thread.join(timeout=2.0)


def _fail(shared, failures, error: Exception) -> None:
    failures.put(f"{type(error).__name__}: {error}")
    with shared.get_lock():
        shared[2] = -1.0


def start_hand_process(address: str, speed: float, homing: bool):
    """Spawn the child; returns (process, shared, target sender, closing event, failures queue)."""
    context = multiprocessing.get_context("spawn")
    shared = context.Array("d", [float("nan"), 0.0, 0.0])
    receiver, sender = context.Pipe(duplex=False)
    closing = context.Event()
    failures = context.Queue()
    process = context.Process(
        target=serve_hand, args=(address, speed, homing, shared, receiver, closing, failures), daemon=True
    )
    process.start()
    return process, shared, sender, closing, failures
