"""Plants: the MuJoCo wheeled plant and the point-robot plant behind one interface."""
import json

import numpy as np
import pytest

from bsi_mj.cli import main
from bsi_mj.plants import HolonomicPlant, OnsetCounter, SimulationUnstable, WheeledPlant
from bsi_mj.mission import build_controller
from bsi_mj.scene import build_scene
from bsi_mj.trial_log import read_log
from controllers.swarm_controller import ControlOutput


def _command(n, wheels=None, velocities=None):
    zeros = np.zeros((n, 2))
    return ControlOutput(
        wheel_speeds_rad_s=zeros if wheels is None else wheels,
        velocities_m_s=zeros if velocities is None else velocities,
        nominal_velocities_m_s=zeros, a=1.0, b=1.0, drift_m_s=np.zeros(2),
    )


def test_onset_counter_counts_starts_not_steps():
    counter = OnsetCounter()
    for keys in ([1, 2], [1, 2], [2], [], [1], [1, 3]):
        counter.update(np.array(keys, dtype=np.int64))
    assert counter.onsets == 4  # 1 and 2 start, 1 starts again, 3 starts


def test_wheeled_plant_follows_control_ticks_and_reports_poses():
    scene = build_scene("lab", 3, seed=0)
    plant = WheeledPlant(scene)
    start = plant.poses()
    np.testing.assert_allclose(start[:, :2], scene.initial_poses[:, :2], atol=1e-6)
    plant.apply(_command(3, wheels=np.full((3, 2), 20.0)))
    for _ in range(30):
        plant.advance(1 / 30)
    assert plant.time_s == pytest.approx(1.0, abs=1e-9)
    assert plant.physics_steps == 500
    moved = plant.poses()[:, :2] - start[:, :2]
    heading = np.column_stack([np.cos(start[:, 2]), np.sin(start[:, 2])])
    forward = np.einsum("ij,ij->i", moved, heading)
    assert np.all(forward > 0.25)  # ~0.3 m in 1 s at 20 rad/s wheels after spin-up


def test_holonomic_plant_moves_exactly_at_the_commanded_velocity():
    scene = build_scene("lab", 3, seed=0)
    plant = HolonomicPlant(scene)
    v = np.array([[0.1, 0.0], [0.0, -0.2], [0.05, 0.05]])
    plant.apply(_command(3, velocities=v))
    plant.advance(0.5)
    np.testing.assert_allclose(plant.poses()[:, :2], scene.initial_poses[:, :2] + 0.5 * v)
    np.testing.assert_allclose(plant.poses()[:, 2], scene.initial_poses[:, 2])


def test_holonomic_plant_counts_geometric_collisions():
    scene = build_scene("lab", 2, seed=0)
    plant = HolonomicPlant(scene)
    gap = scene.initial_poses[1, :2] - scene.initial_poses[0, :2]
    plant.apply(_command(2, velocities=np.vstack([gap, np.zeros(2)])))
    plant.advance(1.0)  # robot 0 lands on robot 1
    assert plant.collisions["robot_robot"] == 1


def test_both_plants_fit_one_controller():
    for plant_cls in (WheeledPlant, HolonomicPlant):
        scene = build_scene("lab", 3, seed=0)
        plant = plant_cls(scene)
        controller = build_controller(scene.map, scene.robot)
        for _ in range(15):
            plant.apply(controller.step(plant.poses(), "disperse", "right"))
            plant.advance(1 / 30)
        assert np.all(np.isfinite(plant.poses()))


def test_nan_state_raises_simulation_unstable():
    plant = WheeledPlant(build_scene("lab", 3, seed=0))
    plant.data.qvel[0] = np.nan
    with pytest.raises(SimulationUnstable, match="unstable"):
        plant.advance(1 / 30)


def test_unstable_run_stops_with_a_message_and_keeps_its_outputs(tmp_path, monkeypatch, capsys):
    real_advance = WheeledPlant.advance
    calls = {"n": 0}

    def advance(self, duration_s):
        calls["n"] += 1
        if calls["n"] == 40:
            self.data.qvel[:] = np.nan
        return real_advance(self, duration_s)

    monkeypatch.setattr(WheeledPlant, "advance", advance)
    out = tmp_path / "run"
    code = main(["run", "--map", "lab", "--robots", "3", "--out", str(out), "--quiet"])
    assert code == 1
    assert "physics went unstable" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "unstable" and summary["success"] is False
    log = read_log(out / "trial.h5")
    assert log.rows("ticks") == 40 and log.final["ended"] == "unstable"


def test_map_with_non_positive_gain_is_refused(tmp_path, capsys):
    from models import model_path

    text = model_path("lab.xml").read_text().replace(
        'name="mission_formation_gain" data="40"', 'name="mission_formation_gain" data="-2"')
    bad = tmp_path / "badlab.xml"
    bad.write_text(text)
    assert main(["run", "--map", str(bad), "--robots", "3", "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "formation_gain" in err[0]
    assert not (tmp_path / "r").exists()
