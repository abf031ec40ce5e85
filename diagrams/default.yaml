# ram_drake scenarios. Load one with `ram-drake simulate --scenario diagrams/default.yaml
# --scenario-name Default`, override fields inline with --scenario-text "{simulation_duration: 0.5}".
# Units: metres, radians unless a field says deg, seconds.

Default:
  simulation_duration: 2.0
  directives:
  - add_directives:
      file: package://ram_drake_models/panda_on_table.dmd.yaml
  arm:
    gravity_compensation: true
  cameras:
    camera0:
      name: camera0
      width: 640
      height: 480
      focal: !FovDegrees { y: 50.0 }
      clipping_near: 0.1
      clipping_far: 4.0
      z_near: 0.1
      z_far: 3.5
      renderer_class: RenderEngineVtk
      renderer_name: vtk
      rgb: true
      depth: true
      label: true
      # Over the robot's left shoulder, looking at the workspace in front of it (0.65, 0, 0.12).
      X_PB:
        base_frame: world
        translation: [-0.2, 0.5, 0.95]
        rotation: !Rpy { deg: [-130.09, 0.0, -120.47] }

# A small, quick variant for tests and smoke runs.
Smoke:
  simulation_duration: 0.1
  directives:
  - add_directives:
      file: package://ram_drake_models/panda_on_table.dmd.yaml
  cameras:
    camera0:
      name: camera0
      width: 160
      height: 120
      focal: !FovDegrees { y: 50.0 }
      renderer_class: RenderEngineVtk
      renderer_name: vtk
      X_PB:
        base_frame: world
        translation: [-0.2, 0.5, 0.95]
        rotation: !Rpy { deg: [-130.09, 0.0, -120.47] }

# Every option the scenario offers, set to a non-default value (the CLI smoke test runs it).
OneOfEverything:
  simulation_duration: 0.1
  simulator_config:
    integration_scheme: runge_kutta3
    max_step_size: 0.01
    publish_every_time_step: false
  plant_config:
    time_step: 0.005
    discrete_contact_approximation: sap
    sap_near_rigid_threshold: 0.1
    contact_model: hydroelastic_with_fallback
  directives:
  - add_directives:
      file: package://ram_drake_models/panda_on_table.dmd.yaml
  arm:
    gravity_compensation: true
  hand:
    default_force_limit: 30.0
  cameras:
    camera0:
      name: camera0
      width: 160
      height: 120
      focal: !FocalLength { x: 150.0, y: 150.0 }
      center_x: 80.0
      center_y: 60.0
      renderer_class: RenderEngineVtk
      renderer_name: vtk
      X_PB:
        base_frame: world
        translation: [-0.2, 0.5, 0.95]
        rotation: !Rpy { deg: [-130.09, 0.0, -120.47] }
    overhead:
      name: overhead
      width: 96
      height: 64
      focal: !FovDegrees { y: 60.0 }
      renderer_class: RenderEngineVtk
      renderer_name: vtk_overhead
      X_PB:
        base_frame: world
        translation: [0.6, 0.0, 1.4]
        rotation: !Rpy { deg: [180.0, 0.0, 90.0] }
  lcm_buses:
    default:
      lcm_url: memq://null
  visualization:
    publish_period: 0.05
    publish_contacts: true
    publish_proximity: true
    enable_meshcat_creation: false
