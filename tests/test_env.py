"""The dm_control environment: poses in, Theta out, through the shared controller."""
import numpy as np
import pytest

from bsi_mj.env import load
from controllers.gains import get_preset


@pytest.fixture(scope="module")
def env():
    return load("lab", robots=3, seed=0, time_limit_s=20.0)


def test_reset_gives_start_poses_and_specs(env):
    step = env.reset()
    assert step.first()
    assert step.observation["poses"].shape == (3, 3)
    assert env.action_spec().shape == (4,)
    assert set(env.observation_spec()) == {"poses", "centroid_m", "leg", "route_fraction"}
    assert int(step.observation["leg"][0]) == 1


def test_driving_along_leg_one_earns_progress(env):
    env.reset()
    a, b = get_preset("paper-hardware").gains_si("disperse", 3)
    theta = np.array([40 * a, 40 * b, 0.2, 0.0])  # formation gain 40, drift right along leg 1
    start = env.reset().observation["centroid_m"].copy()
    total = 0.0
    for _ in range(60):  # 2 s at 30 Hz
        step = env.step(theta)
        total += step.reward
    moved = step.observation["centroid_m"] - start
    assert moved[0] > 0.25 and abs(moved[1]) < 0.1
    assert total > 0.02  # fraction of the route


def test_bad_theta_is_rejected(env):
    env.reset()
    with pytest.raises(ValueError, match="gains must be finite and > 0"):
        env.step(np.array([0.0, 1e-5, 0.1, 0.0]))
