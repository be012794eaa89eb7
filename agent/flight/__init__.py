"""Flying a delivery over MAVLink (``python -m agent.fly`` is its command line, ``agent/fly.py``), one job a module:

- ``config``: what a flight is asked (``FlyConfig``) and gives back (``FlightResult``), the default network;
- ``pilot``: the ``Pilot``, observation -> decision, no I/O (the environment's own observer, decoder and judge);
- ``link``: the link's set-up (camera, the autopilot's frame, the fence, its speed limits) and the setpoint's
  MAVLink form;
- ``geometry``: pure geometry in the mission's frame (the fence margin, the way down);
- ``flight``: the ``Flight``, phase by phase, from connecting to the safe end;
- ``records``: result.json, flight.jsonl and trajectory.png (``recorded_flight``);
- ``embedded``: the embedded ``sitl_bridge`` in a child process, and ``fly_many`` against one;
- ``delivery``: one delivery end to end (``fly``, ``deliver``), as the command line flies it.
"""
