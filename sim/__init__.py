"""The simulated PR2 world (SAPIEN 3, CPU rendering through Mesa lavapipe).

Modules, from the bottom up (import what you need; nothing heavy is imported here). The PR2
model, its kinematics and transforms are in :mod:`robot`, shared with the executor.

- :mod:`sim.robot_sim`    the PR2 articulation: drives, software gripper coupling, gravity compensation
- :mod:`sim.world`        :class:`~sim.world.World`: reset(task, config|seed), step(targets), state, render
- :mod:`sim.camera`       head RGB-D camera and PNG/JPEG encoding
- :mod:`sim.fiducials`    ArUco markers on object faces
- :mod:`sim.tasks`        tasks registered by name (configurations, objects, success predicates)
- :mod:`sim.teachers`     scripted teachers registered by task (end-effector targets + teleop events)
- :mod:`sim.messages`     world state <-> :mod:`schemas.messages`
"""
