"""The impedance controller's settings, as the scenario YAML holds them (Drake-free).

No `from __future__ import annotations` here: pydrake's yaml_load_typed reads the field types.
"""

from dataclasses import dataclass, field


@dataclass
class ImpedanceControllerConfig:
    """Gains and limits of the impedance controller (ram_drake.systems.controller), in the range
    Franka's own examples use. Damping is 2 zeta sqrt(K) for unit inertia, shaped by the TCP's
    apparent inertia (Cartesian) so that zeta = 1 is critically damped on the real arm."""

    # s between torque updates: two simulation steps (the Panda's own loop runs at 1 ms; at 5 ms the
    # Python controller costs about what the physics does; diagrams/hardware.yaml sets 2 ms).
    control_period: float = 0.005
    joint_stiffness: list[float] = field(
        default_factory=lambda: [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
    )  # Nm/rad per joint
    joint_damping_ratio: float = 1.0  # zeta
    cartesian_translational: float = 600.0  # N/m
    cartesian_rotational: float = 30.0  # Nm/rad
    cartesian_damping_ratio: float = 1.0  # zeta
    nullspace_stiffness: float = 10.0  # Nm/rad
    compensate_gravity: bool = False  # the Panda (and PandaSimDriver) compensate gravity already
    dtau_max: float = 1000.0  # Nm/s, torque-rate limit
