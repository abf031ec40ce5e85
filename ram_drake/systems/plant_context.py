"""A cache entry holding a controller plant's context at the robot's measured state.

Controllers and planners evaluate kinematics and dynamics of the arm model at the measured state;
keeping that plant context in the system's cache (instead of a member) keeps every value in the
Context, so runs are reproducible and cloned contexts stay independent.
"""

from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import CacheEntry, InputPort, LeafSystem, ValueProducer


def declare_plant_context_cache(
    system: LeafSystem, plant: MultibodyPlant, state_port: InputPort
) -> CacheEntry:
    """Declare on `system` a cache entry: plant's context with [q; v] from `state_port` (or q only)."""

    def calc(context, value: AbstractValue) -> None:
        x = state_port.Eval(context)
        plant_context = value.get_mutable_value()
        if len(x) == plant.num_positions():
            plant.SetPositions(plant_context, x)
        else:
            plant.SetPositionsAndVelocities(plant_context, x)

    return system.DeclareCacheEntry(
        f"{plant.get_name() or 'plant'} context at {state_port.get_name()}",
        ValueProducer(allocate=lambda: AbstractValue.Make(plant.CreateDefaultContext()), calc=calc),
        {state_port.ticket()},
    )
