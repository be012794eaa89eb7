# D3: another heading, straight up the street: nothing in the way.
name: D3
world: neighborhood
home: {lat_deg: 41.2757, lon_deg: 1.9871, alt_m: 0.0}
start: {north_m: 0.0, east_m: 0.0, yaw_deg: 0.0}
destination: {north_m: 137.0, east_m: -5.0}
goal_radius_m: 3.0
cruise_alt_m: 5.0
geofence: {north_min_m: -10.0, north_max_m: 150.0, east_min_m: -60.0, east_max_m: 10.0, alt_min_m: 1.0, alt_max_m: 12.0}
time_limit_steps: 120
