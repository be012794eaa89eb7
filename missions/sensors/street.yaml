# A street as it is: stereo depth, the street's GNSS and traffic together
# (missions/sensors/stereo.yaml, gnss.yaml and traffic.yaml).
camera: {model: stereo, baseline_m: 0.095}
gnss: {horizontal_std_m: 0.3, vertical_std_m: 0.5, bias_std_m: 1.0, bias_tau_s: 60, outage_rate_per_min: 0.5,
       outage_duration_s: [2, 8]}
traffic: {cars: 8, car_speed_mps: [2, 6], people: 12, walk_speed_mps: [0.8, 1.6]}
