"""Writes models/panda/panda_arm_mujoco.xml: the Panda arm with its hand as a payload, for MuJoCo, mesh-free.

    python models/panda/generate_panda_mjcf.py            # rewrite the model file
    python models/panda/generate_panda_mjcf.py --check    # exit 1 if the committed file is stale

The stand-in robot (franka-sim, `ram-drake hardware rehearse`) simulates this model behind the
libfranka protocol; without it franka-sim would download a model of its own. Every number comes from
ram_drake/panda.py and models/panda/generate_panda.py, so the stand-in has the dynamics the Drake
station simulates: Craig DH kinematics, Gaz et al. link inertias, the Panda's joint limits, the same
rotor inertia (armature) and viscous damping per joint, and the hand with half-open fingers lumped
into one rigid body on the flange (franka-sim's own gripper server stands in for the fingers).
Bodies and joints are named panda_link0..7 / panda_joint1..7 (franka-sim finds the arm by the
*joint1 prefix and reports link7's origin as the end effector). Geometry is visual only (no
contacts): franka-sim's scene has nothing to touch, and without *_collision geoms its
self-collision reflex stays off.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from generate_panda import JOINT_DAMPING, ROTOR_INERTIA, hand_payload_inertia  # noqa: E402

from ram_drake import panda  # noqa: E402

MJCF_FILE = Path(__file__).with_name("panda_arm_mujoco.xml")
WHITE = "0.95 0.95 0.95 1"
DARK = "0.25 0.25 0.27 1"


def fmt(values) -> str:
    return " ".join(f"{v:.9g}" if abs(v) > 1e-12 else "0" for v in np.atleast_1d(values))


def quat_about_x(angle: float) -> np.ndarray:
    """MuJoCo quaternion (w x y z) of a rotation by `angle` about x."""
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def quat_about_z(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def inertial(mass: float, com, inertia) -> str:
    """An <inertial> element; inertia as (ixx, iyy, izz, ixy, ixz, iyz), kg m^2 about the COM."""
    return f'<inertial pos="{fmt(com)}" mass="{mass:.9g}" fullinertia="{fmt(inertia)}"/>'


def link_origin(i: int) -> np.ndarray:
    """Origin of link frame i (1..7) in link frame i-1: the DH step RotX(alpha) TransX(a) TransZ(d)."""
    a, d, alpha = panda.DH_A[i - 1], panda.DH_D[i - 1], panda.DH_ALPHA[i - 1]
    return np.array([a, -d * np.sin(alpha), d * np.cos(alpha)])


def shell(name: str, p0: np.ndarray, p1: np.ndarray, radius: float) -> str:
    if np.linalg.norm(p1 - p0) < 1e-6:
        return ""
    return f'<geom name="{name}_visual" type="capsule" fromto="{fmt(p0)} {fmt(p1)}" size="{radius}" rgba="{WHITE}"/>'


def link_body(i: int, indent: str, inner: str) -> str:
    name = f"panda_link{i}"
    link = panda.LINK_INERTIAS[name]
    lines = []
    if i == 0:
        lines.append(f'<body name="{name}">')
        lines.append(
            f'  <geom name="{name}_visual" type="box" pos="-0.04 0 0.05" size="0.11 0.09 0.05" rgba="{WHITE}"/>'
        )
    else:
        k = i - 1
        lines.append(
            f'<body name="{name}" pos="{fmt(link_origin(i))}" quat="{fmt(quat_about_x(panda.DH_ALPHA[k]))}">'
        )
        lines.append(
            f'  <joint name="panda_joint{i}" axis="0 0 1" range="{panda.Q_MIN[k]} {panda.Q_MAX[k]}" '
            f'actuatorfrcrange="{-panda.TAU_MAX[k]} {panda.TAU_MAX[k]}"/>'
        )
        lines.append(
            f'  <geom name="{name}_housing" type="cylinder" fromto="0 0 -0.05 0 0 0.05" size="0.06" rgba="{DARK}"/>'
        )
    lines.append(f"  {inertial(link.mass, link.com, link.inertia)}")
    if i < 7:
        start = np.array([0.0, 0.0, 0.1 if i == 0 else 0.0])
        lines.append("  " + shell(f"{name}_shell", start, link_origin(i + 1), 0.055 if i < 5 else 0.045))
    else:
        lines.append("  " + shell(f"{name}_shell", np.zeros(3), np.array([0.0, 0.0, panda.FLANGE_D]), 0.045))
    body = "\n".join(indent + line for line in lines if line.strip()) + "\n"
    return body + inner + f"{indent}</body>\n"


def hand_body(indent: str) -> str:
    mass, com, inertia = hand_payload_inertia()
    full = (inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2])
    return (
        f'{indent}<body name="panda_hand" pos="0 0 {panda.FLANGE_D}" quat="{fmt(quat_about_z(panda.HAND_YAW))}">\n'
        f"{indent}  {inertial(mass, com, full)}\n"
        f'{indent}  <geom name="panda_hand_visual" type="box" pos="0 0 0.03" size="0.03 0.1 0.0275" rgba="{WHITE}"/>\n'
        f'{indent}  <site name="panda_tcp" pos="0 0 {panda.TCP_OFFSET}" size="0.005"/>\n'
        f"{indent}</body>\n"
    )


def mjcf() -> str:
    inner = hand_body("  " * 10)
    for i in range(7, -1, -1):
        inner = link_body(i, "  " * (i + 2), inner)
    return f"""<?xml version="1.0"?>
<!-- GENERATED by models/panda/generate_panda_mjcf.py from ram_drake/panda.py: edit those, not this file.
     The Franka Emika Panda arm for the stand-in robot (franka-sim over the libfranka protocol), without
     meshes. Kinematics: Craig DH table (Franka Control Interface documentation). Limits: Franka joint
     limit tables. Link masses and inertias: Gaz et al., IEEE RA-L 2019, as tabulated in franka_ros.
     The hand (fingers half open) is one rigid payload on the flange. Geometry is visual only. -->
<mujoco model="panda">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint armature="{ROTOR_INERTIA}" damping="{JOINT_DAMPING}"/>
    <geom contype="0" conaffinity="0" group="1"/>
  </default>
  <worldbody>
{inner}  </worldbody>
</mujoco>
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if the committed model is stale")
    args = parser.parse_args()
    text = mjcf()
    if args.check:
        if not MJCF_FILE.exists() or MJCF_FILE.read_text() != text:
            print(f"{MJCF_FILE} is stale: run python {Path(__file__).name}", file=sys.stderr)
            return 1
        return 0
    MJCF_FILE.write_text(text)
    print(f"wrote {MJCF_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
