"""The depth band a mission's camera gives (``sim.mission.Camera``): the exact ray-cast band or stereo.

One function for every place that renders what the drone sees -- the environments, the bridge's camera
stream, ``agent.virtual_camera`` and ``sim.show`` -- so that a mission's ``camera: {model: stereo}`` means
the same depth in training, in flight and over MAVLink.
"""

from __future__ import annotations

import numpy as np

from sim.camera import CameraModel, render_depth
from sim.mission import Camera
from sim.world import World


def sense_depth(world: World, pos_ned: np.ndarray, yaw_rad: np.ndarray, camera: CameraModel, sensor: Camera,
                noise_key: np.ndarray | None = None, noise_frac: float = 0.0, out: np.ndarray | None = None,
                span: np.ndarray | None = None) -> np.ndarray:
    """The band (N, band_rows, width) float32 metres of N cameras at ``pos_ned`` (N, 3) headed ``yaw_rad`` (N,):
    ``render_depth`` (with its noise) for ``raycast``, ``sim.stereo.render_stereo_depth`` for ``stereo`` (whose
    errors are its own: the noise arguments are not used). ``out``, ``span`` as ``render_depth`` takes them."""
    if sensor.model == "raycast":
        return render_depth(world, pos_ned, yaw_rad, camera, noise_key, noise_frac, out=out, span=span)
    from sim.stereo import StereoModel, render_stereo_depth
    band = render_stereo_depth(world, pos_ned, yaw_rad, camera, StereoModel(baseline_m=sensor.baseline_m), span)
    if out is None:
        return band
    out[...] = band
    return out
