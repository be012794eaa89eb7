"""Sensor randomisation in training (``sim.randomise``) and its fitted stereo camera (``sim.stereo_fit``)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.train import TrainConfig, train_config
from sim.camera import CameraModel, frame_keys, render_depth
from sim.config import ConfigError, from_dict
from sim.depth import sense_depth
from sim.env import DeliveryVecEnv
from sim.mission import Camera
from sim.mission_loader import resolve_mission
from sim.randomise import SensorRandomisation
from sim.stereo import StereoModel
from sim.tasks import TaskPool, street_starts, world_bounds
from sim.world_loader import load_mission_world

CAMERA = CameraModel()
FIT = Camera("stereo_fit", 0.095)


def _street_views(n: int, seed: int = 0):
    mission = resolve_mission("missions/D1.yaml")
    world = load_mission_world(mission)
    starts = street_starts(world, mission.cruise_alt_m, world_bounds(world))
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(starts), n, replace=False)
    return world, np.c_[starts[pick], np.full(n, -mission.cruise_alt_m)], rng.uniform(-np.pi, np.pi, n)


def _rel(band, truth, lo, hi):
    sel = (truth >= lo) & (truth < hi)
    return np.abs(band[sel] - truth[sel]) / truth[sel]


def test_the_fitted_stereo_camera_errs_as_the_stereo_camera_does():
    """On 24 street views: within 10 m the median error is that of SGBM's band (2.7 % in the bench; under 5 %
    here), it grows with the range, the same frame key gives the same band and another key another; the
    sky stays the range, and a surface just inside the range often reads the range (its noisy disparity falls
    beyond it)."""
    world, pos, yaw = _street_views(24)
    truth = render_depth(world, pos, yaw, CAMERA)
    keys = frame_keys(np.arange(24, dtype=np.uint64), np.zeros(24, dtype=np.uint64))
    band = sense_depth(world, pos, yaw, CAMERA, FIT, keys)
    within = _rel(band, truth, 0.0, 10.0)
    assert within.size > 1000 and 0.01 < np.median(within) < 0.05, np.median(within)
    near, far = np.median(_rel(band, truth, 1.0, 4.0)), np.median(_rel(band, truth, 6.0, 10.0))
    assert far > 1.5 * near, (near, far)
    assert np.array_equal(band, sense_depth(world, pos, yaw, CAMERA, FIT, keys))
    assert not np.array_equal(band, sense_depth(world, pos, yaw, CAMERA, FIT, keys + np.uint64(1)))
    sky = truth >= CAMERA.max_range_m
    assert sky.any() and np.all(band[sky] == CAMERA.max_range_m)
    edge = (truth > 18.0) & (truth < CAMERA.max_range_m)
    mid = (truth > 5.0) & (truth < 8.0)
    assert np.mean(band[edge] == CAMERA.max_range_m) > 0.2 > 20 * np.mean(band[mid] == CAMERA.max_range_m)
    # a smaller baseline errs more, as the real pair does (bench: 5 cm 6.1 % against 9.5 cm's 2.7 %)
    narrow = sense_depth(world, pos, yaw, CAMERA, Camera("stereo_fit", 0.05), keys)
    assert np.median(_rel(narrow, truth, 0.0, 10.0)) > 1.5 * np.median(within)
    assert StereoModel().focal_px(CAMERA) == pytest.approx(300.0)  # the pair the fit was made for


def test_one_band_call_gives_each_camera_its_own_model(tmp_path):
    world, pos, yaw = _street_views(6, seed=1)
    keys = np.arange(6, dtype=np.uint64)
    cams = [Camera(), FIT, Camera(), FIT, Camera("stereo_fit", 0.06), Camera()]
    mixed = sense_depth(world, pos, yaw, CAMERA, cams, keys, 0.01)
    for i, cam in enumerate(cams):
        alone = sense_depth(world, pos[i:i + 1], yaw[i:i + 1], CAMERA, cam, keys[i:i + 1], 0.01)
        assert np.array_equal(mixed[i], alone[0]), i
    with pytest.raises(ValueError, match="one camera per position"):
        sense_depth(world, pos, yaw, CAMERA, cams[:2], keys)


def test_a_randomise_block_is_strict():
    with pytest.raises(ConfigError, match=r"randomise.stereo_share: must be within \[0, 1\]"):
        from_dict(TrainConfig, {"randomise": {"stereo_share": 1.5}})
    with pytest.raises(ConfigError, match=r"randomise.cars: expected \[min, max\]"):
        from_dict(TrainConfig, {"randomise": {"cars": [5, 2]}})
    with pytest.raises(ConfigError, match=r"randomise.people\[1\]: expected an integer"):
        from_dict(TrainConfig, {"randomise": {"people": [0, 2.5]}})
    with pytest.raises(ConfigError, match="run.yaml: randomise.gnss_shares: unknown key"):
        train_config({"randomise": {"gnss_shares": 0.5}}, "run.yaml")
    cfg = from_dict(TrainConfig, {"randomise": {"traffic_share": 0.25}})
    assert cfg.randomise == SensorRandomisation(traffic_share=0.25)


def _run(seed: int, steps: int = 60):
    env = DeliveryVecEnv(num_envs=8, mission="missions/D1.yaml", state="jnn3d", actions="horizontal", frame_stack=2,
                         observe_bearing=True, tasks=TaskPool(worlds="procedural:0-9", distance_m=(10.0, 40.0)),
                         randomise=SensorRandomisation(people=(5, 20)))
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    seen, images = [], []
    for _ in range(steps):
        seen.append([(m.name, m.camera, m.gnss, m.traffic) for m in env.missions])
        obs, *_ = env.step(rng.integers(0, env.single_action_space.n, 8))
        images.append(obs["image"].copy())
    return env, seen, np.stack(images)


def test_each_episode_draws_its_own_sensors_and_the_same_seed_draws_the_same():
    env, seen, images = _run(3)
    sensed = {s[1:] for step in seen for s in step}
    assert {c.model for c, _, _ in sensed} == {"raycast", "stereo_fit"}
    assert {g.active for _, g, _ in sensed} == {False, True} and {t.active for _, _, t in sensed} == {False, True}
    # what each vehicle senses now: traffic in its own world alone, GNSS error on its own position alone
    for i, m in enumerate(env.missions):
        rows = int(env.world_span[i, 1] - env.world_span[i, 0])
        assert rows == env._fixed_worlds[i].size + (m.traffic.cars + m.traffic.people), i
    err = np.abs(env.known_pos_ned - env.vehicle.pos_ned)[:, :2].max(axis=1)
    exact = np.array([not m.gnss.active for m in env.missions])
    assert np.all(err[exact] == 0.0)
    assert np.any(err[~exact] > 0.0)
    again, seen_again, images_again = _run(3)
    assert seen == seen_again and np.array_equal(images, images_again)
    _, seen_other, _ = _run(4)
    assert seen_other != seen


def test_without_a_randomise_block_the_episodes_are_as_before():
    """Randomisation draws from streams of its own: the same seed, the same tasks and starts without it (and,
    with nothing to draw, the same frames)."""
    kwargs = dict(num_envs=4, mission="missions/D1.yaml", state="jnn3d", actions="horizontal", observe_bearing=True,
                  tasks=TaskPool(worlds="procedural:0-9", distance_m=(10.0, 40.0)))
    a, b = DeliveryVecEnv(**kwargs), DeliveryVecEnv(**kwargs, randomise=SensorRandomisation(
        stereo_share=0.0, gnss_share=0.0, traffic_share=0.0))
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    assert [m.name for m in a.missions] == [m.name for m in b.missions]  # the task drawn first, then the sensors
    assert all(m.camera == Camera() and not m.gnss.active and not m.traffic.active for m in b.missions)
    assert np.array_equal(a.vehicle.pos_ned, b.vehicle.pos_ned) and np.array_equal(oa["image"], ob["image"])
    for _ in range(40):
        actions = np.ones(4, dtype=np.int64)
        oa, *_ = a.step(actions)
        ob, *_ = b.step(actions)
    assert [m.name for m in a.missions] == [m.name for m in b.missions] and np.array_equal(oa["image"], ob["image"])


def test_other_drones_are_drawn_only_where_a_range_allows_them():
    """With ``drones`` (0, 0), the default, a draw takes the nine values it always took (the runs before drones
    draw as they did); with a range, a tenth: the drones of a traffic episode, the other blocks as without."""
    mission = resolve_mission("missions/D1.yaml")
    plain, busy = SensorRandomisation(traffic_share=0.6), SensorRandomisation(traffic_share=0.6, drones=(2, 8))
    rng, same = np.random.default_rng(5), np.random.default_rng(5)
    plain.draw(mission, rng)
    same.random(), same.uniform(), same.random(), same.uniform(size=3), same.random(), same.integers(13)
    same.integers(21)
    assert rng.random() == same.random()
    counts = []
    for seed in range(40):
        a, b = plain.draw(mission, np.random.default_rng(seed)), busy.draw(mission, np.random.default_rng(seed))
        assert (a.camera, a.gnss, a.traffic.cars, a.traffic.people) == (b.camera, b.gnss, b.traffic.cars,
                                                                        b.traffic.people)
        assert a.traffic.drones == 0 and (2 <= b.traffic.drones <= 8 if b.traffic.active else b.traffic.drones == 0)
        counts.append(b.traffic.drones)
    assert len(set(counts) - {0}) >= 4 and 0 in counts
    with pytest.raises(ConfigError, match=r"drones: expected \[min, max\]"):
        SensorRandomisation(drones=(3, 1))
