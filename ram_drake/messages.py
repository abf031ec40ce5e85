"""The messages that cross layers: affordances, grasp (or push) plans, the sequencer's status and
the controller's setpoint.

Small frozen dataclasses over numpy arrays, with no Drake imports, so perception, control, the
oracle, the sequencer and the evaluation share them without importing a planner or a LeafSystem.
Poses are 4x4 homogeneous matrices in the world frame W, positions in metres, joint angles in rad.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ram_drake import panda

if TYPE_CHECKING:  # the grasp sampler's candidate type (a plan only carries it along) and the gains
    from ram_drake.control.grasp import GraspCandidate
    from ram_drake.control.impedance import CartesianImpedanceGains, JointImpedanceGains

# How the hand makes contact: "grasp" closes the fingers on the part and pulls or lifts it; "push"
# closes them first and presses the fingertips on the part's surface (closing a door or a drawer).
CONTACT_KINDS = ("grasp", "push")
# The contact a task of each kind uses (ram_drake.tasks.registry.KINDS). Closing pushes: once a door
# is open its handle often faces away from the camera, while its outer face can always be pushed.
CONTACT_FOR_TASK_KIND = {"open": "grasp", "close": "push", "pickup": "grasp"}


def contact_for_task_kind(kind: str) -> str:
    """The contact kind ("grasp" or "push") for a task kind ("open", "close" or "pickup")."""
    if kind not in CONTACT_FOR_TASK_KIND:
        raise ValueError(f"unknown task kind {kind!r}; use one of {sorted(CONTACT_FOR_TASK_KIND)}")
    return CONTACT_FOR_TASK_KIND[kind]


@dataclass(frozen=True)
class WorldAffordance:
    """An affordance ready for execution: contact point and post-contact direction in the world W.

    contact: "grasp" (hold the part at p_WC and move it along direction_W) or "push" (press on the
    surface at p_WC along direction_W).
    """

    p_WC: np.ndarray  # (3,) m
    direction_W: np.ndarray  # (3,) unit
    info: dict = field(default_factory=dict)  # where it came from (e.g. RAM's retrieved record)
    contact: str = "grasp"

    def __post_init__(self) -> None:
        p = np.asarray(self.p_WC, dtype=float).reshape(3)
        d = np.asarray(self.direction_W, dtype=float).reshape(3)
        norm = np.linalg.norm(d)
        if not (np.all(np.isfinite(p)) and np.isfinite(norm) and norm > 1e-9):
            raise ValueError(f"affordance needs a finite contact and a non-zero direction, got {p}, {d}")
        if self.contact not in CONTACT_KINDS:
            raise ValueError(f"affordance contact must be one of {CONTACT_KINDS}, got {self.contact!r}")
        object.__setattr__(self, "p_WC", p)
        object.__setattr__(self, "direction_W", d / norm)


@dataclass(frozen=True)
class GraspPlan:
    """Where the hand goes: pre-grasp and grasp TCP poses (4x4 in W), their joint goals, the width.

    For a push (contact "push") the "grasp" pose is where the closed fingertips stop just short of
    the surface, the pre-grasp pose further back along the push, width 0 and no candidate.
    """

    X_WG_pregrasp: np.ndarray
    X_WG_grasp: np.ndarray
    q_pregrasp: np.ndarray
    q_grasp: np.ndarray
    width: float  # m, the object's thickness between the pads
    candidate: GraspCandidate | None
    candidates_tried: int  # IK was tried on this many candidates
    contact: str = "grasp"
    # A posture the arm passes through, at rest, on its way to q_pregrasp, where the straight joint
    # line would meet the scene (control/clearance.py); None: straight to q_pregrasp.
    q_via: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.contact not in CONTACT_KINDS:
            raise ValueError(f"plan contact must be one of {CONTACT_KINDS}, got {self.contact!r}")


def empty_grasp_plan() -> GraspPlan:
    """A GraspPlan with identity poses and the home posture: the model value of a plan-typed port."""
    X = np.eye(4)
    return GraspPlan(X, X, panda.Q_HOME.copy(), panda.Q_HOME.copy(), 0.0, None, 0)


class Phase(enum.Enum):
    """The episode's phases (ram_drake.control.sequencing), in the order they normally run."""

    PLAN = "plan"  # waiting for a valid measured state
    PERCEIVE = "perceive"  # moving to the perception posture, out of the camera's view
    PREGRASP = "pregrasp"
    APPROACH = "approach"
    CLOSE = "close"
    POST_CONTACT = "post_contact"
    RELEASE = "release"
    RETREAT = "retreat"
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class SequencerStatus:
    """What the sequencer reports: its phase, and when finished whether it completed or failed why."""

    phase: Phase
    reason: str
    affordance: WorldAffordance | None
    plan: GraspPlan | None
    history: tuple[tuple[float, str], ...]  # (time s, phase value) at each phase change
    details: dict[str, Any] = field(default_factory=dict)  # e.g. post-contact travel (m)

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.FAILED)


@dataclass(frozen=True)
class ImpedanceSetpoint:
    """What the controller tracks: a joint target, or a TCP pose with a nullspace posture.

    mode "joint": q_desired, dq_desired (rad, rad/s) with joint_gains.
    mode "cartesian": X_WG_desired (4x4 TCP pose in W), V_WG_desired ([w; v], world), with
    cartesian_gains; q_desired is then the nullspace posture.
    mode "damp": no target, joint damping only (while no valid state is known).
    """

    mode: str
    q_desired: np.ndarray
    dq_desired: np.ndarray = field(default_factory=lambda: np.zeros(panda.NUM_JOINTS))
    X_WG_desired: np.ndarray | None = None
    V_WG_desired: np.ndarray | None = None
    joint_gains: JointImpedanceGains | None = None
    cartesian_gains: CartesianImpedanceGains | None = None

    @classmethod
    def hold(cls, q: np.ndarray, gains: JointImpedanceGains | None = None) -> ImpedanceSetpoint:
        return cls("joint", np.asarray(q, dtype=float), joint_gains=gains)

    @classmethod
    def damp(cls) -> ImpedanceSetpoint:
        return cls("damp", np.zeros(panda.NUM_JOINTS))
