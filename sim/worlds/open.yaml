# An empty field: nothing stands on it. For the benches that measure the autopilot and its link (the fence
# attack, the fuzz, the soak, PX4's examples) rather than the flying between obstacles.
name: open
