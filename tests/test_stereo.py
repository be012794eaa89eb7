"""Stereo depth (``sim.stereo``): a rendered pair matched by OpenCV's StereoSGBM, against the ray-cast truth."""

from __future__ import annotations

import numpy as np
import pytest

from sim.camera import CameraModel, render_depth
from sim.mission import resolve_mission
from sim.stereo import StereoModel, band_from_pair_depth, match_depth, render_pair, render_stereo_depth
from sim.tasks import street_starts, world_bounds
from sim.world import load_mission_world, load_world

CAMERA = CameraModel()


def _wall_world(tmp_path, north_m: float):
    """An empty field with one house whose south wall faces a camera at the origin from ``north_m`` metres."""
    path = tmp_path / f"wall{north_m:g}.yaml"
    path.write_text(f"name: wall\nhouses: [{{north_m: {north_m + 2.0}, east_m: 0, length_m: 4, width_m: 30, "
                    f"height_m: 12}}]\n")
    return load_world(str(path))


def _relative_error(band: np.ndarray, truth: np.ndarray, lo_m: float, hi_m: float) -> np.ndarray:
    sel = (truth >= lo_m) & (truth < hi_m)
    return np.abs(band[sel] - truth[sel]) / truth[sel]


@pytest.mark.parametrize("wall_m", [3.0, 6.0, 9.0])
def test_a_wall_ahead_is_measured_within_six_percent(tmp_path, wall_m):
    """A wall square to the view, the matcher's worst case: every pixel has the same disparity, and SGBM's
    sub-pixel fit leans to whole pixels (its "pixel locking"): at 6 m the 4.75 px read as 5, 5.0 % short.
    Streets, whose disparities vary, do better (the next test)."""
    world = _wall_world(tmp_path, wall_m)
    pos, yaw = np.array([[0.0, 0.0, -5.0]]), np.zeros(1)
    truth = render_depth(world, pos, yaw, CAMERA)
    band = render_stereo_depth(world, pos, yaw, CAMERA)
    assert band.shape == truth.shape and band.dtype == np.float32
    err = _relative_error(band, truth, 0.0, 10.0)
    assert err.size > 0.5 * truth.size  # the wall fills most of the band
    assert np.median(err) < 0.06, np.median(err)


def test_in_the_neighbourhood_within_ten_metres_the_median_error_is_under_five_percent_and_grows_with_range():
    """From 24 fixed street points of the built-in neighbourhood, headings drawn once: the band's median error
    against the ray-cast band is under 5 % of the range within 10 m, and larger at 6-10 m than at 1-4 m (one
    pixel of disparity is Z**2 / (f B) metres)."""
    mission = resolve_mission("missions/D1.yaml")
    world = load_mission_world(mission)
    starts = street_starts(world, mission.cruise_alt_m, world_bounds(world))
    rng = np.random.default_rng(0)
    pick = rng.choice(len(starts), 24, replace=False)
    pos = np.c_[starts[pick], np.full(24, -mission.cruise_alt_m)]
    yaw = rng.uniform(-np.pi, np.pi, 24)
    truth = render_depth(world, pos, yaw, CAMERA)
    band = render_stereo_depth(world, pos, yaw, CAMERA)
    within = _relative_error(band, truth, 0.0, 10.0)
    assert within.size > 1000 and np.median(within) < 0.05, np.median(within)
    near, far = np.median(_relative_error(band, truth, 1.0, 4.0)), np.median(_relative_error(band, truth, 6.0, 10.0))
    assert far > near, (near, far)
    again = render_stereo_depth(world, pos, yaw, CAMERA)
    assert np.array_equal(band, again)  # the same scene, the same depth


def test_the_sky_is_a_hole_and_reads_the_cameras_range(tmp_path):
    """Above the horizon of an empty field there is nothing to match: the pair's depth is NaN there, and the
    band reads the camera's range, as the ray-cast band does for the sky."""
    world = load_world(str(_empty(tmp_path)))
    pos, yaw = np.array([[0.0, 0.0, -5.0]]), np.zeros(1)
    stereo = StereoModel()
    left, right, truth = render_pair(world, pos, yaw, CAMERA, stereo)
    depth = match_depth(left, right, stereo.focal_px(CAMERA), stereo)
    sky = truth >= 59.0  # nothing within the pair's rendering range
    assert sky.any() and np.isnan(depth[sky]).mean() > 0.95
    band = band_from_pair_depth(depth, stereo.upsample, stereo.num_disparities, CAMERA.max_range_m)
    top = band[0, : CAMERA.band_rows // 2]
    assert np.all(top == CAMERA.max_range_m)


def _empty(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("name: empty\n")
    return path


def test_a_bad_stereo_model_is_refused_naming_the_field():
    for bad, field in ((StereoModel(baseline_m=0.0), "baseline_m"), (StereoModel(num_disparities=40), "num_disparities"),
                       (StereoModel(block_size=4), "block_size"), (StereoModel(upsample=0), "upsample")):
        with pytest.raises(ValueError, match=field):
            bad.validate()
