"""The simulation task suite: objects, randomisation, success predicates and the benchmark.

- registry: the paper's 13 tasks (TASKS, get_task, resolve_task, Task, TaskError) with their
  thresholds, pose ranges, distractors and memory / evaluation instance splits;
- episode: Task.make_episode(seed, split) -> Episode (directives, set_initial_state, success monitor);
- success: SuccessPredicate and SuccessMonitor (DoF of interest, hold time, robot limits);
- objects: the object library generated from parameters (library, articulated, pickable, handles,
  sdf_model) and its description format (spec: ObjectDescription, JointSpec, PartSpec, ObjectSpec);
- part_mask: the handle's image mask (its box, occluded by depth) and the distance-to-mask metric;
- user_tasks: user-supplied SDF/URDF models with a YAML task spec (`ram-drake tasks add`);
- commands: `ram-drake tasks list|show|export|add`.
"""
