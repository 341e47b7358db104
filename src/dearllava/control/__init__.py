"""Vehicle descriptions and path following shared by the simulator (``sim``, ``eval``) and the real-robot
runtime (``robot``), so neither imports the other's internals.

* :mod:`.vehicle`: ``RobotState``, footprints, ``HunterSEConfig`` / ``PointRobotConfig``, Ackermann
  relations (``ackermann_yaw_rate``, ``ackermann_steer_for_curvature``, ``ackermann_steer_for_yaw_rate``);
* :mod:`.follower`: ``PurePursuit`` / ``PurePursuitConfig``;
* :mod:`.loop`: the closed-loop rules both loops apply (when to re-plan, when a plan is unusable).

Imports only ``geometry``-level code (numpy, errors): it sits beside ``losses/costmap`` in the
import order.
"""
