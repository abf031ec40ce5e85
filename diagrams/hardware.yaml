# The real robot: a Franka Panda through drake-franka-driver, the Franka Hand through an LCM bridge,
# and camera0 as lcmt_image_array messages (DRAKE_RGBD_CAMERA_IMAGES_camera0). The ports are the
# simulated station's, so the same controllers and perception run unchanged. Units: m, rad, s.
#   ram-drake diagram --scenario diagrams/hardware.yaml --scenario-name Hardware --out hw.svg

Hardware:
  simulator_config:
    target_realtime_rate: 1.0      # the diagram runs against the wall clock
    publish_every_time_step: false
  directives:                      # the robot's model, for controllers and planners (not simulated)
  - add_directives:
      file: package://ram_drake_models/panda_on_table.dmd.yaml
  arm: !PandaLcmDriver
    lcm_bus: robot
    command_channel: PANDA_COMMAND
    status_channel: PANDA_STATUS
    command_period: 0.001
  hand: !HandLcmDriver
    lcm_bus: robot
    command_channel: HAND_COMMAND
    status_channel: HAND_STATUS
  controller:
    control_period: 0.002          # s: the robot's own loop runs at 1 ms (the simulated one at 5 ms)
  lcm_buses:
    robot:
      lcm_url: udpm://239.255.76.67:7667?ttl=0
  cameras:
    camera0:                       # calibrate: intrinsics and the camera's pose in the robot's world
      name: camera0
      lcm_bus: robot
      width: 640
      height: 480
      focal: !FocalLength { x: 615.0, y: 615.0 }
      center_x: 320.0
      center_y: 240.0
      X_PB:
        base_frame: world
        translation: [-0.2, 0.5, 0.95]
        rotation: !Rpy { deg: [-130.09, 0.0, -120.47] }
