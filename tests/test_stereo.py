"""Stereo depth (``sim.stereo``): a rendered pair matched by OpenCV's StereoSGBM, against the ray-cast truth."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim.camera import CameraModel, render_depth
from sim.config import ConfigError
from sim.depth import sense_depth
from sim.mission import load_sensors
from sim.mission_loader import resolve_mission
from sim.stereo import StereoModel, band_from_pair_depth, match_depth, render_pair, render_stereo_depth
from sim.tasks import street_starts, world_bounds
from sim.world_loader import load_mission_world, load_world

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
    for bad, field in ((StereoModel(baseline_m=0.0), "baseline_m"),
                       (StereoModel(num_disparities=40), "num_disparities"),
                       (StereoModel(block_size=4), "block_size"), (StereoModel(upsample=0), "upsample")):
        with pytest.raises(ValueError, match=field):
            bad.validate()


# ---------------------------------------------------------------------- a mission's camera: one depth everywhere
def test_a_mission_names_its_camera_strictly(tmp_path):
    from sim.mission import MissionError
    from sim.mission_loader import load_mission
    path = tmp_path / "m.yaml"
    path.write_text("name: S\ndestination: {north_m: 30, east_m: 0}\ncamera: {model: stereo, baseline_m: 0.05}\n")
    assert load_mission(path).camera.model == "stereo" and load_mission(path).camera.baseline_m == 0.05
    path.write_text("name: S\ndestination: {north_m: 30, east_m: 0}\ncamera: {model: lidar}\n")
    with pytest.raises(MissionError, match=r"camera\.model.*raycast, stereo"):
        load_mission(path)


def test_the_environment_sees_what_a_stereo_camera_gives():
    """``camera: {model: stereo}``: the environments' depth band is ``render_stereo_depth`` at the vehicles' poses
    (no added noise), not the ray-cast band."""
    from dataclasses import replace

    from sim.env import DeliveryVecEnv
    from sim.mission import with_camera
    mission = with_camera(resolve_mission("missions/D1.yaml"), "stereo")
    env = DeliveryVecEnv(num_envs=3, mission=mission, state="jnn3d")
    env.reset(seed=4)
    pos, yaw = env.vehicle.pos_ned.copy(), env.vehicle.yaw_rad.copy()
    stereo = render_stereo_depth(env.world, pos, yaw, CameraModel(max_range_m=mission.depth_max_m))
    assert np.array_equal(env._depth, stereo)
    exact = render_depth(env.world, pos, yaw, CameraModel(max_range_m=mission.depth_max_m))
    assert not np.array_equal(stereo, exact)
    with pytest.raises(ValueError, match="model"):
        with_camera(mission, "sonar")
    assert replace(mission.camera, model="raycast") == with_camera(mission, "raycast").camera


def test_the_bridge_streams_stereo_depth_with_camera_model_stereo():
    """``sitl_bridge serve --camera-model stereo``: the depth stream carries the stereo band at the frame's pose
    (to the stream's millimetres, but where a pose sent as float32 moves a match)."""
    from agent.vehicle_link import DepthCamera, VehicleLink
    from sitl_bridge import Bridge
    from sitl_bridge.ports import loopback_config
    from sitl_bridge.px4 import FlightMode
    cfg = loopback_config(speed=8.0, noise=False, camera_model="stereo")
    with Bridge(cfg) as bridge:
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = DepthCamera(f"udp://127.0.0.1:{cfg.camera_port}")
        try:
            link.wait_autopilot(10.0)
            link.wait_health(10.0)
            link.arm()
            link.takeoff(bridge.mission.home.alt_m + 5.0)
            tel = link.telemetry
            link.until(lambda: tel.mode == FlightMode.HOLD and tel.local is not None and -tel.local.z > 4.9, 60.0,
                       "the take-off")
            cam.frames()  # what came during the climb
            frame = link.until(lambda: next(iter(cam.frames()), None), 10.0, "a depth frame")
        finally:
            link.close()
            cam.close()
    pos, yaw = np.array([frame.pose[:3]]), np.array([frame.pose[5]])
    world = load_mission_world(resolve_mission(cfg.mission))
    stereo = render_stereo_depth(world, pos, yaw, CAMERA)[0]
    assert np.mean(np.abs(frame.depth_m - stereo) < 0.01) > 0.95
    assert np.mean(np.abs(frame.depth_m - render_depth(world, pos, yaw, CAMERA)[0]) > 0.01) > 0.2


def test_the_band_is_each_blocks_nanmedian_of_the_matched_depths():
    """The pooling kernel against numpy: each block's nanmedian (the two middle values' mean for an even count),
    clipped to the range, the range where nothing matched; on depths with holes, blocks all holes, values past
    the range and blocks of even counts."""
    rng = np.random.default_rng(3)
    up, margin, far = 6, 16, 20.0
    depth = rng.uniform(0.5, 30.0, (3, 2 * up, 5 * up + 2 * margin)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = np.nan
    depth[0, :up, margin:margin + up] = np.nan  # a block with nothing matched
    depth[1, :up, margin + up:margin + 2 * up].flat[::2] = np.nan  # 18 of 36: an even count
    band = band_from_pair_depth(depth, up, margin, far)
    blocks = depth[:, :, margin:-margin].reshape(3, 2, up, 5, up).transpose(0, 1, 3, 2, 4).reshape(3, 2, 5, -1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # nanmedian of the all-NaN block
        expected = np.where(np.isfinite(blocks).any(-1), np.minimum(np.nanmedian(blocks, -1), far), far)
    np.testing.assert_allclose(band, expected.astype(np.float32), rtol=1e-6)
    assert band[0, 0, 0] == far
    with pytest.raises(ValueError, match="float32 depth"):
        band_from_pair_depth(depth[:, :, :-1], up, margin, far)


def test_blank_image_regions_are_holes_not_the_walls_the_matchers_smoothing_makes():
    """Down a street of procedural:5005 (a validation world) the band's camera sees nothing within its range, and
    the pair sees only faint far texture: SGBM's smoothing fills it with a wall 6-7 m ahead over the band's top
    14 rows (1,400 pixels) unless blank windows are holes (``texture_threshold``, the default); with it none."""
    world = load_world("procedural:5005")
    pos, yaw = np.array([[10.0, -3.0, -5.0]]), np.array([-2.7529969])
    truth = render_depth(world, pos, yaw, CAMERA)
    assert np.all(truth >= CAMERA.max_range_m)
    plain = render_stereo_depth(world, pos, yaw, CAMERA, StereoModel(texture_threshold=0.0))
    assert (plain < 10.0).sum() > 1000
    assert np.all(render_stereo_depth(world, pos, yaw, CAMERA) >= CAMERA.max_range_m)
    with pytest.raises(ValueError, match="texture_threshold"):
        StereoModel(texture_threshold=-1.0).validate()


def test_a_sensor_overlay_sets_the_texture_check_and_a_bad_one_is_refused_naming_file_and_field(tmp_path):
    """``camera: {model: stereo, texture_threshold: ...}`` reaches the matcher; a negative one is refused."""
    good, bad = tmp_path / "raw.yaml", tmp_path / "bad.yaml"
    good.write_text("camera: {model: stereo, texture_threshold: 0}\n")
    bad.write_text("camera: {model: stereo, texture_threshold: -2}\n")
    assert load_sensors(good).camera.texture_threshold == 0.0
    world = load_world("procedural:5005")
    pos, yaw = np.array([[10.0, -3.0, -5.0]]), np.array([-2.7529969])
    raw = sense_depth(world, pos, yaw, CAMERA, load_sensors(good).camera)
    assert (raw < 10.0).sum() > 1000  # as without the check (the test above)
    with pytest.raises(ConfigError, match=r"bad\.yaml.*texture_threshold"):
        load_sensors(bad)


def test_the_shipped_sensor_overlays_load_and_only_the_raw_one_is_without_the_texture_check():
    from pathlib import Path
    folder = Path(__file__).resolve().parent.parent / "missions" / "sensors"
    loaded = {p.stem: load_sensors(p) for p in sorted(folder.glob("*.yaml"))}
    assert {"stereo", "stereo_raw", "gnss", "traffic", "street"} <= set(loaded)
    cameras = {name: s.camera for name, s in loaded.items() if s.camera is not None}
    assert cameras["stereo_raw"].texture_threshold == 0.0
    assert all(c.texture_threshold == 1.0 for name, c in cameras.items() if name != "stereo_raw")
