"""The impedance controller: joint or Cartesian impedance at the Panda's TCP, as a Drake LeafSystem."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ram_drake import panda
from ram_drake.control.impedance import (
    CartesianImpedanceGains,
    JointImpedanceGains,
    cartesian_impedance_torque,
    inertia_shaped_damping,
    joint_impedance_torque,
    limit_torque,
)
from ram_drake.control.impedance_config import ImpedanceControllerConfig
from ram_drake.messages import ImpedanceSetpoint
from ram_drake.systems.plant_context import declare_plant_context_cache

_DAMP = ImpedanceSetpoint.damp()
_ZERO_VELOCITY = np.zeros(panda.NUM_JOINTS)
_ZERO_STIFFNESS = np.zeros(panda.NUM_JOINTS)
_ORIGIN = np.zeros(3)


def joint_gains(config: ImpedanceControllerConfig) -> JointImpedanceGains:
    return JointImpedanceGains.from_stiffness(np.array(config.joint_stiffness), config.joint_damping_ratio)


def cartesian_gains(config: ImpedanceControllerConfig) -> CartesianImpedanceGains:
    return CartesianImpedanceGains.isotropic(
        config.cartesian_translational,
        config.cartesian_rotational,
        config.cartesian_damping_ratio,
        config.nullspace_stiffness,
    )


class ImpedanceController(LeafSystem):
    """Torque commands for the Panda from an ImpedanceSetpoint, saturated and rate-limited.

    .. pydrake_system::

        name: ImpedanceController
        input_ports:
        - panda.state_estimated
        - setpoint
        output_ports:
        - panda.torque_commanded

    The torque is recomputed every control_period from the measured state (a discrete update, as on
    the real robot) with Coriolis terms from `controller_plant` (the arm carrying the hand; gravity
    too if config.compensate_gravity), then limited to |tau| <= tau_max and |dtau/dt| <= dtau_max.
    With no setpoint connected it only damps the joints (no stiffness: the arm is not held in place).
    """

    def __init__(self, controller_plant: MultibodyPlant, config: ImpedanceControllerConfig | None = None):
        super().__init__()
        self._plant = controller_plant
        self._config = config or ImpedanceControllerConfig()
        self._tcp = controller_plant.GetFrameByName("panda_tcp")
        self._world = controller_plant.world_frame()
        self._joint_gains = joint_gains(self._config)
        self._cartesian_gains = cartesian_gains(self._config)
        n = panda.NUM_JOINTS
        self._state = self.DeclareVectorInputPort("panda.state_estimated", 2 * n)
        self._setpoint = self.DeclareAbstractInputPort(
            "setpoint", AbstractValue.Make(ImpedanceSetpoint.hold(panda.Q_HOME))
        )
        self._plant_context = declare_plant_context_cache(self, controller_plant, self._state)
        self._torque = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(self._config.control_period, 0.0, self._UpdateTorque)
        self.DeclareVectorOutputPort(
            "panda.torque_commanded", n, self._CalcTorque, {self.discrete_state_ticket(self._torque)}
        )

    @property
    def config(self) -> ImpedanceControllerConfig:
        return self._config

    def desired_torque(self, context: Context) -> np.ndarray:
        """The impedance law's torque (Nm) before saturation and rate limiting."""
        plant, plant_context = self._plant, self._plant_context.Eval(context)
        x = self._state.Eval(context)
        n = panda.NUM_JOINTS
        q, dq = x[:n], x[n:]
        setpoint = self._setpoint.Eval(context) if self._setpoint.HasValue(context) else _DAMP
        coriolis = plant.CalcBiasTerm(plant_context)
        gravity = (
            plant.CalcGravityGeneralizedForces(plant_context) if self._config.compensate_gravity else None
        )
        if setpoint.mode == "joint":
            gains = setpoint.joint_gains or self._joint_gains
            return joint_impedance_torque(
                q, dq, setpoint.q_desired, setpoint.dq_desired, gains, coriolis, gravity
            )
        if setpoint.mode == "damp":  # no target: stiffness off, damping on
            gains = setpoint.joint_gains or self._joint_gains
            return joint_impedance_torque(
                q,
                dq,
                q,
                _ZERO_VELOCITY,
                JointImpedanceGains(_ZERO_STIFFNESS, gains.damping),
                coriolis,
                gravity,
            )
        if setpoint.mode != "cartesian" or setpoint.X_WG_desired is None:
            raise ValueError(
                f"setpoint mode {setpoint.mode!r}: use 'joint', 'damp', or 'cartesian' with X_WG_desired"
            )
        X_WG = self._tcp.CalcPoseInWorld(plant_context).GetAsMatrix4()
        J_WG = plant.CalcJacobianSpatialVelocity(
            plant_context, JacobianWrtVariable.kV, self._tcp, _ORIGIN, self._world, self._world
        )
        gains = inertia_shaped_damping(
            setpoint.cartesian_gains or self._cartesian_gains,
            J_WG,
            plant.CalcMassMatrix(plant_context),
            self._config.cartesian_damping_ratio,
        )
        return cartesian_impedance_torque(
            X_WG,
            setpoint.X_WG_desired,
            J_WG,
            q,
            dq,
            setpoint.q_desired,
            gains,
            coriolis,
            gravity,
            V_WGd=setpoint.V_WG_desired,
        )

    def _UpdateTorque(self, context: Context, discrete_state: DiscreteValues) -> None:
        tau_prev = context.get_discrete_state(self._torque).get_value()
        tau = limit_torque(
            self.desired_torque(context),
            tau_prev,
            self._config.control_period,
            dtau_max=self._config.dtau_max,
        )
        discrete_state.set_value(self._torque, tau)

    def _CalcTorque(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._torque).get_value())
