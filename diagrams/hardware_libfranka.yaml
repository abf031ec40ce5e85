# The real robot through libfranka: a Franka Panda / FR3 in torque mode (its 1 kHz loop in a process of
# its own), the Franka Hand through libfranka's gripper interface, and camera0 as lcmt_image_array
# messages (DRAKE_RGBD_CAMERA_IMAGES_camera0). The ports are the simulated station's, so the same
# controllers and perception run unchanged. Units: m, rad, s, Nm.
#   ram-drake hardware rehearse        # the same drivers against the stand-in robot on 127.0.0.1
#   ram-drake hardware recover --robot-ip 172.16.0.2   # clear a reflex

Hardware:
  simulator_config:
    target_realtime_rate: 1.0      # the diagram runs against the wall clock
    publish_every_time_step: false
  directives:                      # the robot's model, for controllers and planners (not simulated)
  - add_directives:
      file: package://ram_drake_models/panda_on_table.dmd.yaml
  controller:                      # half the simulation's joint stiffness: at 600 Nm/rad the dtau_max
    joint_stiffness: [300.0, 300.0, 300.0, 300.0, 125.0, 75.0, 25.0]  # limit (1 Nm/ms) sets the light
                                   # wrist modes oscillating when the loop runs below 1 kHz
  arm: !PandaLibfrankaDriver
    robot_ip: 172.16.0.2           # the robot's FCI address (Desk: Settings > Network)
    exchange_period: 0.002         # s between state/command exchanges with the diagram
    first_state_timeout: 5.0       # s
    state_timeout: 0.1             # s: watchdog on the newest measured state's age
    command_timeout: 0.1           # s: the 1 kHz loop brakes when the newest command is older
  hand: !FrankaHandLibfrankaDriver
    robot_ip: 172.16.0.2
    speed: 0.1                     # m/s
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

# The stand-in robot (franka-sim on 127.0.0.1, `ram-drake hardware rehearse`): the same drivers, no
# camera (the stand-in has none), and an LCM bus that stays in-process.
Rehearsal:
  simulator_config:
    target_realtime_rate: 1.0
    publish_every_time_step: false
  directives:
  - add_directives:
      file: package://ram_drake_models/panda_on_table.dmd.yaml
  controller:                      # half the simulation's joint stiffness: at 600 Nm/rad the dtau_max
    joint_stiffness: [300.0, 300.0, 300.0, 300.0, 125.0, 75.0, 25.0]  # limit (1 Nm/ms) sets the light
                                   # wrist modes oscillating when the loop runs below 1 kHz
  arm: !PandaLibfrankaDriver
    robot_ip: 127.0.0.1
    state_timeout: 0.5             # s: the stand-in shares the computer with the diagram (and more):
    command_timeout: 0.5           # s  allow its pauses; a robot's own computer keeps 0.1 s
  hand: !FrankaHandLibfrankaDriver
    robot_ip: 127.0.0.1
