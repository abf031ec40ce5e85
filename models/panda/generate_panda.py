"""Writes models/panda/panda_arm.sdf, panda_hand.sdf and panda_hand_payload.sdf: a Franka Panda for ram_drake.

    python models/panda/generate_panda.py            # rewrite the model file
    python models/panda/generate_panda.py --check    # exit 1 if the committed file is stale

Every number comes from ram_drake/panda.py, whose sources are cited there:
- kinematics: the Craig DH table of the Franka Control Interface documentation; link frame i sits at
  RotX(alpha_i) TransX(a_i) TransZ(d_i) from link frame i-1 and joint i turns about its z axis;
- limits: the Panda joint position, velocity and effort tables;
- dynamics: Gaz et al., IEEE RA-L 2019 (as tabulated in franka_ros), in the DH link frames;
- geometry: simple primitives. Collision is capsules and boxes (fast point contact), fingertips carry
  20 x 8 x 20 mm pads; the arm's self-collision is filtered (its primitives overlap at the joints).
  Visuals are white link shells with dark joint housings so the arm reads as a Panda in Meshcat.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from ram_drake import panda  # noqa: E402

ARM_FILE = Path(__file__).with_name("panda_arm.sdf")
HAND_FILE = Path(__file__).with_name("panda_hand.sdf")
PAYLOAD_FILE = Path(__file__).with_name("panda_hand_payload.sdf")
WHITE = "0.95 0.95 0.95 1"
DARK = "0.25 0.25 0.27 1"
ROTOR_INERTIA = 0.1  # kg m^2 reflected at each arm joint (keeps the light wrist steady at 5 ms steps)
JOINT_DAMPING = 0.5  # N m s / rad, viscous
FINGER_DAMPING = 2.0  # N s / m
# The fingers are servoed by the plant's implicit PD (stable at any step for 15 g fingers); the hand
# driver sets their targets so the squeeze force never exceeds the commanded force limit.
FINGER_KP = 2000.0  # N/m
FINGER_KD = 20.0  # N s/m
HOUSING_RADIUS = 0.06  # m, radius of the joint housings
FINGER_BASE_Z = 0.0584  # m, finger joints' origin along the hand z axis
PAD_SIZE = (0.02, 0.008, 0.02)  # m, x (width) y (thickness, closing axis) z (length)


def fmt(values) -> str:
    return " ".join(f"{v:.9g}" if abs(v) > 1e-12 else "0" for v in values)


def rpy_aligning_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (SDF's fixed-axis X-Y-Z) of a rotation taking +z onto `direction`."""
    z = direction / np.linalg.norm(direction)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    pitch = np.arcsin(-np.clip(R[2, 0], -1, 1))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def next_origin_in_link(i: int) -> np.ndarray:
    """Origin of link frame i+1 expressed in link frame i (i = 0..6), independent of q."""
    a, d, alpha = panda.DH_A[i], panda.DH_D[i], panda.DH_ALPHA[i]
    return np.array([a, -d * np.sin(alpha), d * np.cos(alpha)])


def inertial(name: str) -> str:
    link = panda.LINK_INERTIAS[name]
    ixx, iyy, izz, ixy, ixz, iyz = link.inertia
    return f"""      <inertial>
        <pose>{fmt(link.com)} 0 0 0</pose>
        <mass>{link.mass}</mass>
        <inertia><ixx>{ixx}</ixx><iyy>{iyy}</iyy><izz>{izz}</izz><ixy>{ixy}</ixy><ixz>{ixz}</ixz><iyz>{iyz}</iyz></inertia>
      </inertial>
"""


def cylinder_between(name: str, p0: np.ndarray, p1: np.ndarray, radius: float, color: str) -> str:
    """A visual cylinder (plus a collision capsule) from p0 to p1 in the link frame."""
    length = float(np.linalg.norm(p1 - p0))
    if length < 1e-6:
        return ""
    centre = 0.5 * (p0 + p1)
    rpy = rpy_aligning_z_to(p1 - p0)
    pose = f"<pose>{fmt(centre)} {fmt(rpy)}</pose>"
    return f"""      <visual name="{name}_visual">
        {pose}
        <geometry><cylinder><radius>{radius}</radius><length>{length:.9g}</length></cylinder></geometry>
        <material><diffuse>{color}</diffuse></material>
      </visual>
      <collision name="{name}_collision">
        {pose}
        <geometry><capsule><radius>{radius * panda.SHELL_COLLISION_SCALE:.9g}</radius><length>{length:.9g}</length></capsule></geometry>
      </collision>
"""


def housing(name: str, radius: float, length: float) -> str:
    """A dark joint housing: a cylinder about the link's own z axis (the joint axis)."""
    return f"""      <visual name="{name}_housing">
        <pose>0 0 0 0 0 0</pose>
        <geometry><cylinder><radius>{radius}</radius><length>{length}</length></cylinder></geometry>
        <material><diffuse>{DARK}</diffuse></material>
      </visual>
"""


def arm_link(i: int) -> str:
    name = f"panda_link{i}"
    body = ""
    if i == 0:
        body += f"""      <visual name="base_visual">
        <pose>-0.04 0 0.05 0 0 0</pose>
        <geometry><box><size>0.22 0.18 0.1</size></box></geometry>
        <material><diffuse>{WHITE}</diffuse></material>
      </visual>
      <collision name="base_collision">
        <pose>-0.04 0 0.05 0 0 0</pose>
        <geometry><box><size>0.22 0.18 0.1</size></box></geometry>
      </collision>
"""
    else:
        body += housing(name, HOUSING_RADIUS, 0.12 if i < 5 else 0.1)
    if i < 7:
        target = next_origin_in_link(i)
        start = np.array([0.0, 0.0, panda.LINK0_SHELL_START_Z if i == 0 else 0.0])
        body += cylinder_between(f"{name}_shell", start, target, panda.LINK_SHELL_RADII[i], WHITE)
    else:
        body += cylinder_between(
            f"{name}_shell",
            np.zeros(3),
            np.array([0.0, 0.0, panda.FLANGE_D]),
            panda.LINK_SHELL_RADII[7],
            WHITE,
        )
    if i == 0:
        pose = '<pose relative_to="__model__">0 0 0 0 0 0</pose>'
    else:
        a, d, alpha = panda.DH_A[i - 1], panda.DH_D[i - 1], panda.DH_ALPHA[i - 1]
        origin = np.array([a, -d * np.sin(alpha), d * np.cos(alpha)])
        pose = f'<pose relative_to="panda_link{i - 1}">{fmt(origin)} {fmt([alpha, 0, 0])}</pose>'
    return f"""    <link name="{name}">
      {pose}
{inertial(name)}{body}    </link>
"""


def arm_joint(i: int) -> str:
    k = i - 1
    return f"""    <joint name="panda_joint{i}" type="revolute">
      <parent>panda_link{i - 1}</parent>
      <child>panda_link{i}</child>
      <axis>
        <xyz>0 0 1</xyz>
        <limit>
          <lower>{panda.Q_MIN[k]}</lower><upper>{panda.Q_MAX[k]}</upper>
          <effort>{panda.TAU_MAX[k]}</effort><velocity>{panda.DQ_MAX[k]}</velocity>
        </limit>
        <dynamics><damping>{JOINT_DAMPING}</damping></dynamics>
      </axis>
      <drake:rotor_inertia>{ROTOR_INERTIA}</drake:rotor_inertia>
      <drake:gear_ratio>1.0</drake:gear_ratio>
    </joint>
"""


def hand() -> str:
    hand_inertial = inertial("panda_hand")
    return f"""    <link name="panda_hand">
      <pose relative_to="__model__">0 0 0 0 0 0</pose>
{hand_inertial}      <visual name="hand_body_visual">
        <pose>0 0 0.03 0 0 0</pose>
        <geometry><box><size>0.06 0.2 0.055</size></box></geometry>
        <material><diffuse>{WHITE}</diffuse></material>
      </visual>
      <visual name="hand_mount_visual">
        <pose>0 0 0.005 0 0 0</pose>
        <geometry><cylinder><radius>0.045</radius><length>0.01</length></cylinder></geometry>
        <material><diffuse>{DARK}</diffuse></material>
      </visual>
      <collision name="hand_body_collision">
        <pose>0 0 0.03 0 0 0</pose>
        <geometry><box><size>0.06 0.2 0.055</size></box></geometry>
      </collision>
    </link>
    <frame name="panda_tcp" attached_to="panda_hand">
      <pose>0 0 {panda.TCP_OFFSET} 0 0 0</pose>
    </frame>
{finger(1, +1)}{finger(2, -1)}"""


def finger(index: int, side: int) -> str:
    """Finger `index` slides along side * y of the hand; its pad faces the other finger."""
    name = "panda_leftfinger" if index == 1 else "panda_rightfinger"
    yaw = 0.0 if side > 0 else np.pi
    pad_x, pad_y, pad_z = PAD_SIZE
    # In the finger frame (turned so +y points away from the hand centre): the finger body sits
    # outboard of its pad, the pad's inner face is the contact surface at the finger joint's origin.
    tip_centre_z = panda.TCP_OFFSET - FINGER_BASE_Z
    return f"""    <link name="{name}">
      <pose relative_to="panda_hand">0 0 {FINGER_BASE_Z} 0 0 {yaw:.9g}</pose>
      <inertial>
        <pose>0 0.012 0.03 0 0 0</pose>
        <mass>{panda.FINGER_MASS}</mass>
        <inertia><ixx>2.4e-6</ixx><iyy>1.1e-6</iyy><izz>1.7e-6</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <visual name="{name}_visual">
        <pose>0 0.012 0.027 0 0 0</pose>
        <geometry><box><size>0.02 0.016 0.054</size></box></geometry>
        <material><diffuse>{DARK}</diffuse></material>
      </visual>
      <collision name="{name}_body_collision">
        <pose>0 0.014 0.02 0 0 0</pose>
        <geometry><box><size>0.02 0.012 0.04</size></box></geometry>
      </collision>
      <collision name="{name}_pad_collision">
        <pose>0 {pad_y / 2:.9g} {tip_centre_z:.9g} 0 0 0</pose>
        <geometry><box><size>{pad_x} {pad_y} {pad_z}</size></box></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic>1.0</drake:mu_dynamic>
          <drake:mu_static>1.0</drake:mu_static>
        </drake:proximity_properties>
      </collision>
    </link>
    <joint name="panda_finger_joint{index}" type="prismatic">
      <parent>panda_hand</parent>
      <child>{name}</child>
      <axis>
        <xyz expressed_in="panda_hand">0 {side} 0</xyz>
        <limit>
          <lower>0</lower><upper>{panda.FINGER_TRAVEL}</upper>
          <effort>{panda.GRASP_FORCE_MAX}</effort><velocity>{panda.FINGER_V_MAX}</velocity>
        </limit>
        <dynamics><damping>{FINGER_DAMPING}</damping></dynamics>
      </axis>
      <drake:controller_gains p="{FINGER_KP}" d="{FINGER_KD}"/>
    </joint>
"""


def collision_filter(name: str, members: list[str]) -> str:
    listed = "".join(f"      <drake:member>{m}</drake:member>\n" for m in members)
    return f"""    <drake:collision_filter_group name="{name}">
{listed}      <drake:ignored_collision_filter_group>{name}</drake:ignored_collision_filter_group>
    </drake:collision_filter_group>
"""


HEADER = """<?xml version="1.0"?>
<!-- GENERATED by models/panda/generate_panda.py from ram_drake/panda.py: edit those, not this file.
     Franka Emika Panda {what} for ram_drake. Kinematics: Craig DH table (Franka Control Interface
     documentation). Limits: Franka joint limit tables. Link masses and inertias: Gaz, Cognetti,
     Oliva, Robuffo Giordano, De Luca, "Dynamic identification of the Franka Emika Panda robot with
     retrieval of feasible parameters using penalty-based optimization", IEEE RA-L 2019, as
     tabulated in franka_ros. -->
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
"""


def arm_sdf() -> str:
    links = "".join(arm_link(i) + (arm_joint(i) if i > 0 else "") for i in range(8))
    arm_filter = collision_filter("arm_self", [f"panda_link{i}" for i in range(8)])
    return (
        HEADER.format(what="arm (links 0-7, flange at link7 z = 0.107 m)")
        + f"""  <model name="panda">
{links}{arm_filter}  </model>
</sdf>
"""
    )


def hand_sdf() -> str:
    hand_filter = collision_filter("hand_self", ["panda_hand", "panda_leftfinger", "panda_rightfinger"])
    return (
        HEADER.format(what="hand (weld panda_hand to the arm's flange)")
        + f"""  <model name="hand">
{hand()}{hand_filter}  </model>
</sdf>
"""
    )


def hand_payload_inertia() -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (m, hand frame) and rotational inertia about it (kg m^2) of the hand
    with its fingers half open, lumped into one rigid body."""
    hand_link = panda.LINK_INERTIAS["panda_hand"]
    finger_com_z = FINGER_BASE_Z + 0.03
    masses = [hand_link.mass, panda.FINGER_MASS, panda.FINGER_MASS]
    coms = [np.array(hand_link.com), np.array([0, 0.02, finger_com_z]), np.array([0, -0.02, finger_com_z])]
    ixx, iyy, izz, ixy, ixz, iyz = hand_link.inertia
    inertias = [
        np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]),
        np.zeros((3, 3)),
        np.zeros((3, 3)),
    ]
    mass = sum(masses)
    com = sum(m * c for m, c in zip(masses, coms, strict=True)) / mass
    inertia = np.zeros((3, 3))
    for m, c, inertia_c in zip(masses, coms, inertias, strict=True):
        r = c - com
        inertia += inertia_c + m * (r @ r * np.eye(3) - np.outer(r, r))  # parallel-axis theorem
    return mass, com, inertia


def hand_payload_sdf() -> str:
    """The hand and its fingers (half open) as one rigid body: the payload a controller model carries."""
    mass, com, inertia = hand_payload_inertia()
    return (
        HEADER.format(what="hand as a rigid payload (controller model)")
        + f"""  <model name="hand">
    <link name="panda_hand">
      <inertial>
        <pose>{fmt(com)} 0 0 0</pose>
        <mass>{mass:.9g}</mass>
        <inertia><ixx>{inertia[0, 0]:.9g}</ixx><iyy>{inertia[1, 1]:.9g}</iyy><izz>{inertia[2, 2]:.9g}</izz><ixy>{inertia[0, 1]:.9g}</ixy><ixz>{inertia[0, 2]:.9g}</ixz><iyz>{inertia[1, 2]:.9g}</iyz></inertia>
      </inertial>
    </link>
    <frame name="panda_tcp" attached_to="panda_hand">
      <pose>0 0 {panda.TCP_OFFSET} 0 0 0</pose>
    </frame>
  </model>
</sdf>
"""
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if a committed model is stale")
    args = parser.parse_args()
    stale = False
    for path, text in ((ARM_FILE, arm_sdf()), (HAND_FILE, hand_sdf()), (PAYLOAD_FILE, hand_payload_sdf())):
        if args.check:
            if not path.exists() or path.read_text() != text:
                print(f"{path} is stale: run python {Path(__file__).name}", file=sys.stderr)
                stale = True
        else:
            path.write_text(text)
            print(f"wrote {path}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
