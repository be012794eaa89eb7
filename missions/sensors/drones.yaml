# Other delivery drones (sim.traffic): six flying the streets at 1-3 m/s, 4-6 m above home (the cruise altitudes of
# the built-in missions), each there and back along its street; the fleet's bodies (sim.vehicle_bodies, label drone).
traffic: {drones: 6, drone_speed_mps: [1, 3], drone_alt_m: [4, 6]}
