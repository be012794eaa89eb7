# SGBM stereo as the matcher gives it, without the texture check (sim.stereo.StereoModel.texture_threshold):
# blank windows keep the disparities SGBM's smoothing carried into them. For comparison with stereo.yaml.
camera: {model: stereo, baseline_m: 0.095, texture_threshold: 0}
