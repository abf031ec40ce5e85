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
  controller:                      # the 1 kHz loop renders this joint impedance (see the arm's loop
    joint_stiffness: [150.0, 150.0, 150.0, 150.0, 60.0, 40.0, 12.0]  # gains): a quarter of the
    joint_damping_ratio: 0.7       # simulation's stiffness, 0.7 of its damping ratio
  arm: !PandaLibfrankaDriver
    robot_ip: 172.16.0.2           # the robot's FCI address (Desk: Settings > Network)
    exchange_period: 0.002         # s between state/command exchanges with the diagram
    first_state_timeout: 5.0       # s
    state_timeout: 0.1             # s: watchdog on the newest measured state's age
    command_timeout: 0.1           # s: the 1 kHz loop brakes when the newest command is older
    # The controller's joint impedance (its defaults): stiffness K and damping 2 zeta sqrt(K). Where
    # joints 1 and 3 line up (joint 2 near 0, as in the stand-in's start) their counter-rotation is a
    # light mode that damping sized for unit inertia overdamps 3x (zeta 2.9): at 300 Nm/rad its delay
    # margin was 5 ms, and the stand-in on a loaded computer set it oscillating; at these gains 10 ms.
    loop_stiffness: [150.0, 150.0, 150.0, 150.0, 60.0, 40.0, 12.0]  # Nm/rad
    loop_damping: [17.15, 17.15, 17.15, 17.15, 10.84, 8.85, 4.85]  # Nm s/rad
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
  controller:                      # the 1 kHz loop renders this joint impedance (see the arm's loop
    joint_stiffness: [150.0, 150.0, 150.0, 150.0, 60.0, 40.0, 12.0]  # gains): a quarter of the
    joint_damping_ratio: 0.7       # simulation's stiffness, 0.7 of its damping ratio
  arm: !PandaLibfrankaDriver
    robot_ip: 127.0.0.1
    state_timeout: 0.5             # s: the stand-in shares the computer with the diagram (and more):
    command_timeout: 0.5           # s  allow its pauses; a robot's own computer keeps 0.1 s
                                   # (loop gains: the defaults, the Hardware scenario's)
  hand: !FrankaHandLibfrankaDriver
    robot_ip: 127.0.0.1
