"""Missions load strictly: every bad input names the file, the field and what was expected."""

import textwrap

import pytest

from sim import MissionError, load_mission

GOOD = """\
name: T
world: neighborhood
destination: {north_m: 137.0, east_m: -48.0}
geofence: {north_min_m: -10.0, north_max_m: 150.0, east_min_m: -60.0, east_max_m: 10.0, alt_min_m: 1.0, alt_max_m: 12.0}
"""


def write(tmp_path, text, name="m.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_shipped_missions_load_with_the_papers_destinations(mission_files):
    missions = {m.stem: load_mission(m) for m in mission_files}
    assert {"D1", "D2", "D3"} <= set(missions)
    assert (missions["D1"].destination.north_m, missions["D1"].destination.east_m) == (137.0, -48.0)
    assert (missions["D2"].destination.north_m, missions["D2"].destination.east_m) == (60.0, -15.0)
    assert (missions["D3"].destination.north_m, missions["D3"].destination.east_m) == (137.0, -5.0)
    fence = missions["D1"].geofence
    assert (fence.north_min_m, fence.north_max_m, fence.east_min_m, fence.east_max_m) == (-10, 150, -60, 10)
    assert (fence.alt_min_m, fence.alt_max_m) == (1.0, 12.0)


def test_defaults_fill_what_is_left_out(tmp_path):
    m = load_mission(write(tmp_path, GOOD))
    assert m.goal_radius_m == 3.0 and m.cruise_alt_m == 5.0 and m.time_limit_steps == 120
    assert m.home.lat_deg == pytest.approx(41.2757)


@pytest.mark.parametrize(
    "text, field, expected",
    [
        (GOOD + "speed: 3\n", "speed", "unknown key"),
        (GOOD + "goal_radius_m: big\n", "goal_radius_m", "expected a number"),
        (GOOD + "time_limit_steps: 1.5\n", "time_limit_steps", "expected an integer"),
        (GOOD + "time_limit_steps: 0\n", "time_limit_steps", "must be >= 1"),
        (GOOD.replace("alt_max_m: 12.0", "alt_max_m: 0.5"), "geofence.alt_max_m", "must be > alt_min_m"),
        (GOOD.replace("north_max_m: 150.0", "north_max_m: -20.0"), "geofence.north_max_m", "must be > north_min_m"),
        (GOOD.replace("north_m: 137.0", "north_m: 170.0"), "destination", "inside the geofence"),
        (GOOD.replace("destination: {north_m: 137.0, east_m: -48.0}\n", ""), "destination", "required key is missing"),
        (GOOD.replace("east_m: -48.0", "east_m: -48.0, up_m: 2"), "destination.up_m", "unknown key"),
        (GOOD + "cruise_alt_m: 15\n", "cruise_alt_m", "inside the fence altitudes"),
        (GOOD + "noise: {depth_frac: -0.1}\n", "noise.depth_frac", "must be >= 0"),
        (GOOD + "home: {lat_deg: 100}\n", "home.lat_deg", "within [-90, 90]"),
        (GOOD + "goal_radius_m: .inf\n", "goal_radius_m", "finite"),
        (GOOD + "step_s: 0.03\n", "step_s", "multiple of the 0.02 s physics step"),
        (GOOD.replace("world: neighborhood", "world: procedural:-1"), None, None),
    ],
)
def test_bad_values_name_file_field_and_expectation(tmp_path, text, field, expected):
    path = write(tmp_path, text)
    if field is None:  # valid as a mission; the world reference is checked when the world loads
        from sim import WorldError, load_world

        with pytest.raises(WorldError, match="integer >= 0"):
            load_world(load_mission(path).world)
        return
    with pytest.raises(MissionError) as err:
        load_mission(path)
    message = str(err.value)
    assert message.startswith(f"{path}: {field}"), message
    assert expected in message
    assert isinstance(err.value, ValueError)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "missing.yaml")
    with pytest.raises(MissionError, match="not valid YAML"):
        load_mission(write(tmp_path, "name: [unclosed\n"))
    with pytest.raises(MissionError, match="expected a mapping"):
        load_mission(write(tmp_path, "- just\n- a list\n"))


def test_unknown_world_is_reported_when_the_env_is_made(tmp_path):
    import gymnasium as gym

    import sim  # noqa: F401 (registers the env)
    from sim import WorldError

    path = write(tmp_path, GOOD.replace("world: neighborhood", "world: atlantis"))
    with pytest.raises(WorldError, match="unknown built-in world 'atlantis'"):
        gym.make("doorstep/Delivery-v0", mission=str(path))


def test_world_file_relative_to_mission_and_its_errors(tmp_path):
    from sim import WorldError, load_world

    (tmp_path / "w.yaml").write_text("name: w\nhouses:\n"
                                     "  - {north_m: 5, east_m: 5, length_m: 4, width_m: 4, height_m: -3}\n")
    m = load_mission(write(tmp_path, GOOD.replace("world: neighborhood", "world: w.yaml")))
    with pytest.raises(WorldError) as err:
        load_world(m.world)
    assert str(err.value).startswith(f"{tmp_path / 'w.yaml'}: houses[0].height_m: must be > 0")
