# A GNSS as a street has it (sim.gnss): 0.3 m of noise on each fix, a bias wandering by 1 m (a minute's
# correlation), and outages of 2-8 s about once every two minutes.
gnss: {horizontal_std_m: 0.3, vertical_std_m: 0.5, bias_std_m: 1.0, bias_tau_s: 60, outage_rate_per_min: 0.5,
       outage_duration_s: [2, 8]}
