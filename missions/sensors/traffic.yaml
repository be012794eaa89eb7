# Moving obstacles (sim.traffic): cars driving the streets at 2-6 m/s, people walking their edges.
traffic: {cars: 8, car_speed_mps: [2, 6], people: 12, walk_speed_mps: [0.8, 1.6]}
