"""The agent on a real robot: a runtime fed by timestamped sensor messages, and ROS 2 over rmw_zenoh.

* :mod:`.runtime`: :class:`~.runtime.AgentRuntime` (grounding -> re-planning every 0.15 m -> pure pursuit,
  safety watchdogs) and its event stream (``grounding``, ``path``, ``command``, ``status``);
* :mod:`.messages`: the middleware-free records it consumes and emits;
* :mod:`.rmw_zenoh`: rmw_zenoh's wire format (keys, liveliness tokens, QoS strings, attachment, gid);
* :mod:`.ros_messages`: ROS 2 messages <-> records (rosbags CDR);
* :mod:`.zenoh_node`: a pure-Python ROS 2 node on a Zenoh session;
* :mod:`.config`: ``robot.yaml``; :mod:`.node`: ``dearllava robot run``; :mod:`.simbridge`: ``dearllava robot sim``.

Import order: ``robot`` sits above ``agent``/``eval`` and below ``cli``; the runtime itself imports only
``control``, ``data.processor.clean_depth``, ``planning`` and (lazily) ``agent``. Zenoh, rosbags and xxhash
(the ``robot`` extra) are needed only by the ROS 2 modules. See docs/robot.md.
"""
