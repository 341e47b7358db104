"""The operator's console in the browser (viser): type a target, watch the robot ground it and drive.

``dearllava console --world campus:1000`` (the simulator) and ``dearllava console --zenoh ENDPOINT``
(a robot) show the same page on the same :class:`~dearllava.robot.runtime.AgentRuntime` events:

* :mod:`.session`: the runtime in its control loop behind the page (the ROS 2 node of
  ``robot run``; for the simulator also ``robot sim``'s simulated robot, in-process);
* :mod:`.feed`: the runtime subscriber that keeps the newest events (references only, in the tick thread);
* :mod:`.render`: images and text drawn from them (pure functions);
* :mod:`.app`: the viser page and its render thread;
* :mod:`.scenarios`: the picker's built-in worlds and starts.

Needs the ``console`` extra (``pip install -e ".[console]"``: viser, plus the ``robot`` extra's packages).
"""
