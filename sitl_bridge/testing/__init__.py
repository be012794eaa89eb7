"""The bridge's test tools, as ``numpy.testing`` is numpy's: what the tests and the benches share. Nothing in
the autopilot (``sitl_bridge`` outside this package) imports it.

- ``gcs``         a pymavlink ground station: wait for a message, drain, commands, fence and mission uploads,
                  heartbeat dating;
- ``datagrams``   the fuzz's hostile datagrams (``Fuzzer``, ``frame_v2``);
- ``flyer``       flights around a fuzz: ``take_off``, ``PatrolFlyer`` (an offboard mission through it);
- ``checks``      the checks after a fuzz (``check_bridge``, ``fly_after``, the landing timed by PX4's descent);
- ``ceiling``     the vehicle against the ceiling of the fence in force during a fuzz (``CeilingWatch``);
- ``fuzz``        the fuzz itself and its phases (``fuzz_bridge``, ``run``, ``PHASES``);
- ``process``     ``python -m sitl_bridge serve`` as a child process (``ServeProcess``, ``serve_ports``,
                  ``stop_process``);
- ``mavsdk_gcs``  a MAVSDK (native 4.x binding) client connected to a bridge, and its health waits.

Import the modules themselves (``from sitl_bridge.testing.gcs import command``): this package imports none of
them, so that each brings only what it needs (``mavsdk_gcs`` imports MAVSDK only when called).
"""
