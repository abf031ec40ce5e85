"""GraspPlannerSystem: a depth image and an affordance -> a reachable grasp plan (on demand)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from ram_drake import panda
from ram_drake.control.grasp import HAND_REACH
from ram_drake.control.grasp_planner import GraspPlannerConfig, GraspPlanningError, plan_grasp
from ram_drake.control.push_planner import plan_push
from ram_drake.geometry import CameraIntrinsics, depth_to_point_cloud, transform_points
from ram_drake.messages import WorldAffordance, empty_grasp_plan


class GraspPlannerSystem(LeafSystem):
    """Samples grasps (antipodal and single-view enclosing) around the affordance's contact, solves IK.

    .. pydrake_system::

        name: GraspPlannerSystem
        input_ports:
        - affordance
        - depth_image
        - panda.position_measured
        output_ports:
        - grasp_plan

    The camera's intrinsics and X_WC come from the scenario. The cloud is cropped to crop_radius
    around the contact (default: the farthest grasp the planner considers plus the hand's reach).
    The sampler's random seed is a numeric parameter (set it per episode). Only evaluated on demand (the
    sequencer asks once per episode).
    """

    def __init__(
        self,
        controller_plant: MultibodyPlant,
        intrinsics: CameraIntrinsics,
        X_WC: np.ndarray,
        config: GraspPlannerConfig | None = None,
        crop_radius: float | None = None,
        random_seed: int = 0,
    ):
        super().__init__()
        self._plant = controller_plant
        self._intrinsics = intrinsics
        self._X_WC = np.asarray(X_WC, dtype=float)
        self._config = config or GraspPlannerConfig()
        # The sampler checks the hand against points up to HAND_REACH beyond the farthest grasp.
        farthest = max(self._config.max_contact_distance, self._config.sampler.contact_radius)
        self._crop_radius = crop_radius or farthest + HAND_REACH
        self._affordance = self.DeclareAbstractInputPort(
            "affordance", AbstractValue.Make(WorldAffordance(np.zeros(3), np.array([1.0, 0.0, 0.0])))
        )
        self._depth = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(intrinsics.width, intrinsics.height))
        )
        self._q = self.DeclareVectorInputPort("panda.position_measured", panda.NUM_JOINTS)
        self._seed_index = self.DeclareNumericParameter(BasicVector([float(random_seed)]))
        self.DeclareAbstractOutputPort(
            "grasp_plan", lambda: AbstractValue.Make(empty_grasp_plan()), self._CalcGraspPlan
        )

    def cloud_near_contact(self, context: Context, affordance: WorldAffordance) -> np.ndarray:
        """World-frame points (N, 3) of the depth image within crop_radius of the contact."""
        depth = np.asarray(self._depth.Eval(context).data, dtype=np.float32)[:, :, 0]
        cloud_C, _ = depth_to_point_cloud(self._intrinsics, depth)
        cloud_W = transform_points(self._X_WC, cloud_C)
        near = np.linalg.norm(cloud_W - affordance.p_WC, axis=1) <= self._crop_radius
        if np.count_nonzero(near) < 50:
            raise GraspPlanningError(
                f"only {np.count_nonzero(near)} depth points within {self._crop_radius} m of the contact "
                f"{np.round(affordance.p_WC, 3).tolist()}: is it in the camera's view?"
            )
        return cloud_W[near]

    def _CalcGraspPlan(self, context: Context, value: AbstractValue) -> None:
        affordance = self._affordance.Eval(context)
        cloud_W = self.cloud_near_contact(context, affordance)
        if affordance.contact == "push":
            value.set_value(plan_push(self._plant, cloud_W, affordance, q_current=self._q.Eval(context)))
            return
        rng = np.random.default_rng(int(context.get_numeric_parameter(self._seed_index).GetAtIndex(0)))
        plan = plan_grasp(
            self._plant, cloud_W, affordance, self._q.Eval(context), self._X_WC[:3, 3], rng, self._config
        )
        value.set_value(plan)
