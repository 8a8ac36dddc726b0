"""The scene builder: N robots composed into a map, placed without overlap, written as MJCF."""
import time

import mujoco
import numpy as np
import pytest

from bsi_mj.cli import main
from bsi_mj.errors import UsageError
from bsi_mj.plants import RobotIndex
from bsi_mj.scene import build_scene, robot_prefix


def test_128_robots_compose_fast_and_without_overlap():
    start = time.perf_counter()
    scene = build_scene("campus", 128, seed=3)
    elapsed = time.perf_counter() - start
    assert elapsed < 1.0
    assert scene.model.nu == 256
    data = mujoco.MjData(scene.model)
    mujoco.mj_forward(scene.model, data)
    poses = RobotIndex(scene.model, 128).poses_from_qpos(data.qpos)
    np.testing.assert_allclose(poses[:, :2], scene.initial_poses[:, :2], atol=1e-9)
    diff = poses[:, None, :2] - poses[None, :, :2]
    dist = np.linalg.norm(diff, axis=-1) + np.eye(128) * 10
    assert dist.min() > 2 * scene.robot.radius_m
    assert scene.map.start.contains(poses[:, :2]).all()
    # no chassis touches another at rest, and every robot stands on its wheels
    for _ in range(50):
        mujoco.mj_step(scene.model, data)
    chassis = {scene.model.geom(robot_prefix(i) + "chassis").id for i in range(128)}
    pairs = data.contact.geom[: data.ncon]
    touching = [(a, b) for a, b in pairs if a in chassis and b in chassis]
    assert touching == []
    assert data.ncon >= 2 * 128  # both wheels of every robot on the floor


def test_512_robots_fit_the_campus_and_the_lab_refuses_them():
    assert build_scene("campus", 512).n_robots == 512
    with pytest.raises(UsageError, match="do not fit in the start region"):
        build_scene("lab", 512)


@pytest.mark.parametrize("n", [0, -3, 513])
def test_bad_robot_counts_are_refused(n):
    with pytest.raises(UsageError, match="--robots"):
        build_scene("campus", n)


def test_same_seed_same_placement():
    a = build_scene("lab", 3, seed=7).initial_poses
    b = build_scene("lab", 3, seed=7).initial_poses
    c = build_scene("lab", 3, seed=8).initial_poses
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_scene_command_writes_a_self_contained_mjcf(tmp_path, capsys):
    out = tmp_path / "scene.xml"
    assert main(["scene", "--map", "lab", "--robots", "3", "--out", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nu == 6
    assert model.camera("gopro").id >= 0 and model.site("route_wp4").id >= 0


def test_unknown_map_is_one_line_exit_2(tmp_path, capsys):
    assert main(["scene", "--map", "moon", "--robots", "3", "--out", str(tmp_path / "s.xml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown map 'moon'" in err[0]
