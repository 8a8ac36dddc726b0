"""The MJCF models: the m3pi drives like a unicycle, and the MuJoCo-free readers agree with MuJoCo."""
import mujoco
import numpy as np
import pytest

from bsi_mj.maps import load_map
from bsi_mj.plants import yaw_from_quat
from controllers.robot_spec import read_robot_geometry
from models import model_path

M3PI = model_path("m3pi.xml")


@pytest.fixture(scope="module")
def robot():
    model = mujoco.MjModel.from_xml_path(str(M3PI))
    return model, read_robot_geometry(M3PI)


def _drive(model, left_rad_s, right_rad_s, settle_s=1.0, measure_s=2.0):
    """Mean forward speed (m/s) and yaw rate (rad/s) after the servos settle."""
    data = mujoco.MjData(model)
    data.ctrl[:] = [left_rad_s, right_rad_s]
    for _ in range(int(settle_s / model.opt.timestep)):
        mujoco.mj_step(model, data)
    start_xy, start_t = data.qpos[:2].copy(), data.time
    yaws = [yaw_from_quat(data.qpos[3:7])]
    for _ in range(int(measure_s / model.opt.timestep)):
        mujoco.mj_step(model, data)
        yaws.append(yaw_from_quat(data.qpos[3:7]))
    elapsed = data.time - start_t
    speed = np.linalg.norm(data.qpos[:2] - start_xy) / elapsed
    yaw_rate = (np.unwrap(yaws)[-1] - yaws[0]) / elapsed
    return speed, yaw_rate


def test_m3pi_loads_alone_with_real_figures(robot):
    model, geometry = robot
    assert model.nu == 2
    assert model.body_subtreemass[model.body("m3pi").id] == pytest.approx(0.282, abs=0.03)
    assert 2 * geometry.radius_m == pytest.approx(0.095)
    assert geometry.wheel_radius_m == pytest.approx(0.016)
    # the velocity servos are limited to the motor's ~700 rpm free-running speed
    assert geometry.max_wheel_rad_s == pytest.approx(700 * 2 * np.pi / 60, rel=0.01)


@pytest.mark.parametrize("wheel_rad_s", [10.0, 25.0, 40.0])
def test_straight_line_speed_matches_unicycle(robot, wheel_rad_s):
    model, geometry = robot
    speed, yaw_rate = _drive(model, wheel_rad_s, wheel_rad_s)
    expected = wheel_rad_s * geometry.wheel_radius_m
    assert speed == pytest.approx(expected, rel=0.05)
    assert abs(yaw_rate) < 0.02


@pytest.mark.parametrize("wheel_rad_s", [10.0, 25.0, 40.0])
def test_turn_in_place_rate_matches_unicycle(robot, wheel_rad_s):
    model, geometry = robot
    speed, yaw_rate = _drive(model, -wheel_rad_s, wheel_rad_s)
    expected = 2 * wheel_rad_s * geometry.wheel_radius_m / geometry.track_m
    assert yaw_rate == pytest.approx(expected, rel=0.05)
    assert speed < 0.01


def test_robot_reader_agrees_with_mujoco(robot):
    model, geometry = robot
    assert geometry.radius_m == pytest.approx(model.geom("chassis").size[0])
    assert geometry.wheel_radius_m == pytest.approx(model.geom("left_wheel").size[0])
    left = model.body("left_wheel").pos
    right = model.body("right_wheel").pos
    assert geometry.track_m == pytest.approx(np.linalg.norm(left - right))
    assert geometry.max_wheel_rad_s == pytest.approx(model.actuator("left_motor").ctrlrange[1])


@pytest.mark.parametrize("name", ["campus", "lab"])
def test_map_reader_agrees_with_mujoco(name):
    spec = load_map(name)
    model = mujoco.MjModel.from_xml_path(str(spec.path))
    for k, wp in enumerate(spec.waypoints_m):
        np.testing.assert_allclose(model.site(f"route_wp{k}").pos[:2], wp)
    for region in (spec.start, spec.goal, spec.narrow, *spec.legs):
        np.testing.assert_allclose(model.site(region.name).pos[:2], region.center_m)
        np.testing.assert_allclose(model.site(region.name).size[:2], region.half_size_m)
    walls = [model.geom(g).name for g in range(model.ngeom) if model.geom(g).name.startswith("wall_")]
    assert sorted(walls) == sorted(w.name for w in spec.walls)
    for cam in ("overview", "gopro"):
        assert model.camera(cam).fovy > 0


@pytest.mark.parametrize("name", ["campus", "lab"])
def test_maps_follow_the_clockwise_four_leg_pattern(name):
    spec = load_map(name)
    assert spec.leg_commands == ("right", "backward", "left", "forward")
    assert spec.start.contains(spec.waypoints_m[0])
    assert spec.goal.contains(spec.waypoints_m[-1])
    assert not spec.goal.contains(spec.start.center_m)
    for k, leg in enumerate(spec.legs):
        assert leg.contains(spec.waypoints_m[k]) and leg.contains(spec.waypoints_m[k + 1])
    # the narrow sector is on leg 3 and narrower (across the leg) than the other legs
    assert spec.legs[2].contains(spec.narrow.center_m)
    widths = [leg.half_size_m[1] if k in (0, 2) else leg.half_size_m[0] for k, leg in enumerate(spec.legs)]
    assert widths[2] < min(widths[0], widths[1], widths[3])


def _passage_width_m(spec):
    """Free width across the narrow sector: between the walls above and below its centre line."""
    x, y = spec.narrow.center_m
    tops, bottoms = [], []
    for w in spec.walls:
        if abs(x - w.center_m[0]) <= w.half_size_m[0]:
            if w.center_m[1] > y:
                tops.append(w.center_m[1] - w.half_size_m[1])
            else:
                bottoms.append(w.center_m[1] + w.half_size_m[1])
    return min(tops) - max(bottoms)


def test_campus_passage_fits_aggregated_swarm_only():
    spec = load_map("campus")
    width = _passage_width_m(spec)
    assert 3.0 < width < 4.3


def test_lab_passage_is_narrow():
    spec = load_map("lab")
    assert _passage_width_m(spec) == pytest.approx(0.55)
