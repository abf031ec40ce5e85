# The Franka Panda (arm + hand) standing on the work table at the world origin.
directives:
- add_model:
    name: table
    file: package://ram_drake_models/table/table.sdf
- add_weld:
    parent: world
    child: table::table_link
- add_model:
    name: panda
    file: package://ram_drake_models/panda/panda_arm.sdf
    default_joint_positions:
      panda_joint1: [0.0]
      panda_joint2: [-0.785398163]
      panda_joint3: [0.0]
      panda_joint4: [-2.35619449]
      panda_joint5: [0.0]
      panda_joint6: [1.570796327]
      panda_joint7: [0.785398163]
- add_weld:
    parent: table::table_link
    child: panda::panda_link0
- add_model:
    name: hand
    file: package://ram_drake_models/panda/panda_hand.sdf
    default_joint_positions:
      panda_finger_joint1: [0.04]
      panda_finger_joint2: [0.04]
- add_weld:
    parent: panda::panda_link7
    child: hand::panda_hand
    X_PC:
      translation: [0, 0, 0.107]
      rotation: !Rpy { deg: [0, 0, -45] }
