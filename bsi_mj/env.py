"""A dm_control environment of the mission, for users who learn swarm policies.

Observation: the robots' poses (M, 3) and the swarm's route progress; action:
Theta = (a_m2_s, b_m3_s, vx_m_s, vy_m_s), the swarm law's gains and common drift, which the
shared :class:`SwarmController` turns into wheel speeds (safety layer included). Reward:
route progress made this step (fraction of the route), minus a penalty per new collision.

Built on dm_control's ``control.Environment`` (a ``dm_env.Environment``) over the same
composed scene as ``bsi-mj run``. Physics runs 16 substeps per 30 Hz control step
(timestep 1/480 s), since dm_control needs a whole number of substeps.
"""
from __future__ import annotations

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from bsi_mj.mission import RouteProgress, build_controller
from bsi_mj.plants import OnsetCounter, RobotIndex
from bsi_mj.scene import build_scene

CONTROL_RATE_HZ = 30.0
SUBSTEPS = 16
COLLISION_PENALTY = 0.01


class SwarmMissionTask(base.Task):
    """The campus or lab mission as a dm_control task with Theta as the action."""

    def __init__(self, scene, safety: bool = True, random=None) -> None:
        super().__init__(random=random)
        self.scene = scene
        self.index = RobotIndex(scene.model, scene.n_robots)
        self.controller = build_controller(scene.map, scene.robot, safety, CONTROL_RATE_HZ)
        self.progress = RouteProgress(scene.map)
        self._fraction = 0.0
        self._robot_pairs = OnsetCounter()
        self._new_collisions = 0
        self._axle_height_m = float(scene.spec.body("r000_m3pi").pos[2])

    def initialize_episode(self, physics) -> None:
        self.progress = RouteProgress(self.scene.map)
        with physics.reset_context():
            self.index.set_poses(physics.data.qpos, self.scene.initial_poses, self._axle_height_m)
        self._fraction = 0.0
        self._robot_pairs = OnsetCounter()

    def action_spec(self, physics):
        a_max = 1.0
        v_max = self.controller.config.max_speed_m_s
        return specs.BoundedArray((4,), np.float64, minimum=[1e-9, 1e-12, -v_max, -v_max],
                                  maximum=[a_max, a_max, v_max, v_max], name="theta")

    def poses(self, physics) -> np.ndarray:
        return self.index.poses_from_qpos(physics.data.qpos)

    def before_step(self, action, physics) -> None:
        a, b, vx, vy = np.asarray(action, dtype=float)
        command = self.controller.step_with_gains(self.poses(physics), a, b, np.array([vx, vy]))
        physics.data.ctrl[self.index.actuator_index] = command.wheel_speeds_rad_s

    def after_step(self, physics) -> None:
        raw = physics.data.ptr  # the mujoco.MjData under dm_control's wrapper
        robot_keys, _ = self.index.contact_pair_keys(raw.contact.geom[: raw.ncon])
        self._new_collisions = self._robot_pairs.update(robot_keys)

    def get_observation(self, physics):
        poses = self.poses(physics)
        centroid = poses[:, :2].mean(axis=0)
        self.progress.update(centroid)
        return {"poses": poses, "centroid_m": centroid,
                "leg": np.array([self.progress.leg], dtype=np.int64),
                "route_fraction": np.array([self.progress.fraction(centroid)])}

    def get_reward(self, physics) -> float:
        fraction = self.progress.fraction(self.poses(physics)[:, :2].mean(axis=0))
        reward = fraction - self._fraction - COLLISION_PENALTY * self._new_collisions
        self._fraction = fraction
        return float(reward)

    def get_termination(self, physics):
        return 0.0 if self.progress.reached_goal else None


def load(map_name: str = "campus", robots: int = 128, seed: int = 0, safety: bool = True,
         time_limit_s: float | None = None) -> control.Environment:
    """A dm_env environment of the mission (``env.reset()``, ``env.step(theta)``)."""
    scene = build_scene(map_name, robots, seed=seed)
    physics = dm_mujoco.Physics.from_xml_string(scene.to_xml())
    physics.model.opt.timestep = 1.0 / (CONTROL_RATE_HZ * SUBSTEPS)
    task = SwarmMissionTask(scene, safety, random=seed)
    limit = scene.map.max_time_s if time_limit_s is None else time_limit_s
    return control.Environment(physics, task, time_limit=limit, n_sub_steps=SUBSTEPS)
