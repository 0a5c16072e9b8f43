"""What any PR2 controller needs, simulated or real: the robot model (joint names, limits,
gripper geometry, the prepared URDF), arm kinematics (pinocchio FK and IK in the torso frame)
and rigid transforms. Nothing here knows about the simulator or the bus."""
