"""Plants: what the controller drives. One interface for MuJoCo wheels and point robots.

A plant has ``poses() -> (M, 3)`` (x_m, y_m, yaw_rad), ``apply(command)`` and
``advance(duration_s)``; the run loop is the same code whichever plant it drives (the
hardware plant of a later issue fits the same seam).

- :class:`WheeledPlant`: the composed MuJoCo scene, wheel speeds to velocity servos,
  2 ms physics steps; collisions are contact onsets read from MuJoCo's contacts.
- :class:`HolonomicPlant`: point robots moved at the commanded control-point velocity,
  the paper's own simulation; collisions are geometric overlap onsets.
"""
from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np

from bsi_mj.errors import UsageError
from bsi_mj.loop import PlantFault
from bsi_mj.scene import ROBOT_BODY, Scene, robot_prefix
from controllers.swarm_controller import ControlOutput


class SimulationUnstable(PlantFault):
    """The physics diverged (NaN or MuJoCo's bad-acceleration reset); the run must stop."""


class Plant(Protocol):
    """The seam every plant fits (simulated or real)."""

    time_s: float
    n_robots: int

    def poses(self) -> np.ndarray: ...

    def apply(self, command: ControlOutput) -> None: ...

    def advance(self, duration_s: float) -> None: ...

    def drain_collisions(self) -> list[tuple[float, int, int, int]]: ...


_NO_KEYS = np.empty(0, dtype=np.int64)
_BAD_STATE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                       mujoco.mjtWarning.mjWARN_BADQACC)


class OnsetCounter:
    """Counts onsets of contact pairs: a pair counts when it starts touching, not per step.

    The keys of pairs that began touching are kept in ``new_keys`` until drained, so the
    run can log which pair collided and when.
    """

    def __init__(self) -> None:
        self._touching = _NO_KEYS
        self.onsets = 0
        self.new_keys: list[int] = []

    def update(self, keys: np.ndarray) -> int:
        """Record the set of pair keys touching now; returns how many just began."""
        if keys.size == 0:
            self._touching = _NO_KEYS
            return 0
        keys = np.unique(keys)
        fresh = keys[~np.isin(keys, self._touching, assume_unique=True)]
        self._touching = keys
        self.onsets += len(fresh)
        self.new_keys.extend(fresh.tolist())
        return len(fresh)

    @property
    def touching(self) -> bool:
        """True while some pair is in contact."""
        return self._touching.size > 0

    def drain(self) -> list[int]:
        keys, self.new_keys = self.new_keys, []
        return keys


def _drain_events(robot_pairs: OnsetCounter, wall_pairs: OnsetCounter, n_robots: int, n_walls: int,
                  time_s: float) -> list[tuple[float, int, int, int]]:
    """(time_s, kind, a, b) of collisions begun since the last drain: kind 0 robot-robot
    (a, b robot indices), kind 1 robot-wall (a robot index, b wall index)."""
    events = [(time_s, 0, k // n_robots, k % n_robots) for k in robot_pairs.drain()]
    events += [(time_s, 1, k // max(n_walls, 1), k % max(n_walls, 1)) for k in wall_pairs.drain()]
    return events


def yaw_from_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    """Heading about +z (rad) of unit quaternions (..., 4) in MuJoCo's w, x, y, z order."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class RobotIndex:
    """Addresses of every robot's joints, actuators and geoms in a composed model."""

    def __init__(self, model: mujoco.MjModel, n_robots: int) -> None:
        self.n_robots = n_robots
        qadr, act = [], []
        for i in range(n_robots):
            p = robot_prefix(i)
            qadr.append(model.jnt_qposadr[model.joint(p + "root").id])
            act.append([model.actuator(p + "left_motor").id, model.actuator(p + "right_motor").id])
        self.qpos_index = np.asarray(qadr)[:, None] + np.arange(7)
        self.actuator_index = np.asarray(act)
        self.geom_robot = np.full(model.ngeom, -1, dtype=np.int64)
        for i in range(n_robots):
            self.geom_robot[model.geom(robot_prefix(i) + "chassis").id] = i
        wall_ids = [g for g in range(model.ngeom) if (model.geom(g).name or "").startswith("wall_")]
        self.geom_is_chassis = self.geom_robot >= 0
        self.geom_wall = np.full(model.ngeom, -1, dtype=np.int64)
        self.geom_wall[wall_ids] = np.arange(len(wall_ids))
        self.n_walls = len(wall_ids)
        self.body_ids = np.array([model.body(robot_prefix(i) + ROBOT_BODY).id for i in range(n_robots)])

    def contact_pair_keys(self, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keys of the robot-robot (i * M + j, i < j) and robot-wall (robot * K + wall) pairs
        among contacts given as geom id pairs (n, 2)."""
        if not self.geom_is_chassis[geoms].any():  # contacts with a chassis are rare
            return _NO_KEYS, _NO_KEYS
        robot = self.geom_robot[geoms]
        touches = robot.max(axis=1) >= 0
        robot, wall = robot[touches], self.geom_wall[geoms[touches]]
        pairs = np.sort(robot[robot.min(axis=1) >= 0], axis=1)
        rw = ((robot >= 0) & (wall[:, ::-1] >= 0)).any(axis=1)
        return (pairs[:, 0] * self.n_robots + pairs[:, 1],
                robot[rw].max(axis=1) * max(self.n_walls, 1) + wall[rw].max(axis=1))

    def poses_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        q = qpos[self.qpos_index]
        return np.column_stack([q[:, 0], q[:, 1], yaw_from_quat(q[:, 3:7])])

    def set_poses(self, qpos: np.ndarray, poses: np.ndarray, height_m: float) -> None:
        """Write planar poses into qpos (level robots at the given axle height)."""
        poses = np.asarray(poses, dtype=float)
        q = np.zeros((self.n_robots, 7))
        q[:, 0:2] = poses[:, :2]
        q[:, 2] = height_m
        q[:, 3] = np.cos(poses[:, 2] / 2.0)
        q[:, 6] = np.sin(poses[:, 2] / 2.0)
        qpos[self.qpos_index] = q


class WheeledPlant:
    """The MuJoCo scene: nonholonomic m3pi robots on velocity-servoed wheels."""

    def __init__(self, scene: Scene, timestep_s: float = 0.002) -> None:
        if not timestep_s > 0:
            raise UsageError(f"physics timestep must be positive (got {timestep_s})")
        self.scene = scene
        self.model = scene.model
        self.model.opt.timestep = timestep_s
        self.data = mujoco.MjData(self.model)
        self.n_robots = scene.n_robots
        self.index = RobotIndex(self.model, self.n_robots)
        self._max_wheel = scene.robot.max_wheel_rad_s
        self._robot_pairs = OnsetCounter()
        self._wall_pairs = OnsetCounter()
        self.physics_steps = 0
        self._target_time_s = 0.0
        mujoco.mj_forward(self.model, self.data)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def collisions(self) -> dict[str, int]:
        return {"robot_robot": self._robot_pairs.onsets, "robot_wall": self._wall_pairs.onsets}

    def poses(self) -> np.ndarray:
        return self.index.poses_from_qpos(self.data.qpos)

    def drain_collisions(self) -> list[tuple[float, int, int, int]]:
        """Collisions begun since the last call, stamped with the current time (see _drain_events)."""
        return _drain_events(self._robot_pairs, self._wall_pairs, self.n_robots, self.index.n_walls, self.time_s)

    def apply(self, command: ControlOutput) -> None:
        wheels = np.clip(command.wheel_speeds_rad_s, -self._max_wheel, self._max_wheel)
        self.data.ctrl[self.index.actuator_index] = wheels

    def _count_contacts(self) -> None:
        robot_keys, wall_keys = self.index.contact_pair_keys(self.data.contact.geom[: self.data.ncon])
        if robot_keys.size or wall_keys.size or self._robot_pairs.touching or self._wall_pairs.touching:
            self._robot_pairs.update(robot_keys)
            self._wall_pairs.update(wall_keys)

    def _bad_state_warnings(self) -> int:
        """MuJoCo's count of bad qpos/qvel/qacc events (it resets the state silently on them)."""
        return sum(self.data.warning[w].number for w in _BAD_STATE_WARNINGS)

    def advance(self, duration_s: float) -> None:
        """Step physics until ``duration_s`` more has passed, counting contact onsets."""
        m, d = self.model, self.data
        # An absolute target keeps the control ticks on the clock (16 or 17 steps of 2 ms
        # for 30 Hz) instead of rounding every tick up.
        self._target_time_s += duration_s
        target = self._target_time_s - 0.5 * m.opt.timestep
        bad_before = self._bad_state_warnings()
        while d.time < target:
            mujoco.mj_step(m, d)
            self.physics_steps += 1
            self._count_contacts()
        if self._bad_state_warnings() != bad_before or not np.all(np.isfinite(d.qpos)):
            raise SimulationUnstable(
                f"physics went unstable at t = {d.time:.3f} s (NaN or bad accelerations); "
                "try a smaller --timestep"
            )


class HolonomicPlant:
    """Point robots that move exactly at the commanded control-point velocity.

    Headings stay as placed (a point robot has none of its own); collision onsets are
    counted geometrically from the same chassis radius and wall boxes as the MuJoCo scene.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.n_robots = scene.n_robots
        self._poses = np.array(scene.initial_poses, dtype=float)
        self.time_s = 0.0
        self._velocity = np.zeros((self.n_robots, 2))
        self._radius = scene.robot.radius_m
        centers, halves, yaws = scene.map.wall_arrays()
        self._wall_center, self._wall_half, self._wall_yaw = centers, halves, yaws
        self._robot_pairs = OnsetCounter()
        self._wall_pairs = OnsetCounter()
        self.physics_steps = 0

    @property
    def collisions(self) -> dict[str, int]:
        return {"robot_robot": self._robot_pairs.onsets, "robot_wall": self._wall_pairs.onsets}

    def poses(self) -> np.ndarray:
        return self._poses.copy()

    def drain_collisions(self) -> list[tuple[float, int, int, int]]:
        """Collisions begun since the last call, stamped with the current time (see _drain_events)."""
        return _drain_events(self._robot_pairs, self._wall_pairs, self.n_robots, len(self._wall_half), self.time_s)

    def apply(self, command: ControlOutput) -> None:
        self._velocity = np.asarray(command.velocities_m_s, dtype=float)

    def _count_contacts(self) -> None:
        xy = self._poses[:, :2]
        diff = xy[:, None, :] - xy[None, :, :]
        dist = np.sqrt((diff**2).sum(-1))
        i, j = np.nonzero(np.triu(dist < 2.0 * self._radius, k=1))
        self._robot_pairs.update(i * self.n_robots + j)
        # distance from each centre to each wall box, in the box's frame
        rel = xy[:, None, :] - self._wall_center[None]
        c, s = np.cos(self._wall_yaw), np.sin(self._wall_yaw)
        local = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], -1)
        outside = np.maximum(np.abs(local) - self._wall_half[None], 0.0)
        r, w = np.nonzero(np.sqrt((outside**2).sum(-1)) < self._radius)
        self._wall_pairs.update(r * len(self._wall_half) + w)

    def advance(self, duration_s: float) -> None:
        self._poses[:, :2] += self._velocity * duration_s
        self.time_s += duration_s
        self.physics_steps += 1
        if not np.all(np.isfinite(self._poses)):
            raise SimulationUnstable(f"robot positions became NaN at t = {self.time_s:.3f} s")
        self._count_contacts()


PLANTS = ("wheeled", "holonomic")


def make_plant(kind: str, scene: Scene, timestep_s: float = 0.002) -> Plant:
    """The plant named ``kind`` ('wheeled' or 'holonomic') over a composed scene."""
    if kind == "wheeled":
        return WheeledPlant(scene, timestep_s)
    if kind == "holonomic":
        return HolonomicPlant(scene)
    raise UsageError(f"unknown plant '{kind}': choose one of {', '.join(PLANTS)}")
