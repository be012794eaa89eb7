# Stereo depth (sim.stereo): a rendered pair 9.5 cm apart matched by OpenCV's StereoSGBM.
# python -m agent.evaluate --model M --mission missions/D1.yaml --sensors missions/sensors/stereo.yaml
camera: {model: stereo, baseline_m: 0.095}
