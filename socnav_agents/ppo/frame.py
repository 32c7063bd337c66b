"""The robot-centric view PPO learns in: observations and actions in the goal frame.

The env's observation and its ``Discrete(80)`` actions are in the world frame, so the same
situation seen from another direction looks different to a network. The PPO baseline works in
the frame whose x axis points from the robot to its goal (SARL's frame):

* **observation**: :func:`robot_centric` — the robot's 6 self entries of
  :func:`socnav_envs.observations.joint_state` (d_g, v_pref, θ, r, v_x, v_y), then per human
  slot the 7 human entries (p_x, p_y, v_x, v_y of the human, its radius, the distance, the
  radius sum; zeros in padded slots), then the mask: one float32 vector of 6 + 8 N;
* **action**: the same 5 speeds × 16 headings, but heading ``2πj/16`` is measured from the
  direction to the goal; :func:`to_world_action` turns it into the env's world-frame action
  with the nearest heading (within half a heading step, 11.25°).

:class:`RobotCentric` wraps an env in both (training), :class:`~socnav_agents.ppo.policy.PPOPolicy`
applies both to the env's own observations (acting in any env of the family, the benchmark's
included).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from socnav_envs.observations import (
    OBS_BOUND,
    SELF_DIM,
    as_dict_obs,
    fit_crowd_slots,
    joint_state,
)

#: Per-human entries of the robot-centric view (joint-state columns 6..12).
HUMAN_FEATURES = 7
NUM_SPEEDS = 5
NUM_HEADINGS = 16
NUM_ACTIONS = NUM_SPEEDS * NUM_HEADINGS


def observation_size(num_slots: int) -> int:
    """Length of the robot-centric vector for ``num_slots`` human slots."""
    return SELF_DIM + num_slots * (HUMAN_FEATURES + 1)


def robot_centric(obs: Any) -> np.ndarray:
    """The robot-centric float32 vector(s) of an env observation (either layout, batched or
    not): self (6), humans (N × 7), mask (N)."""
    states, mask = joint_state(obs, holonomic=True)
    lead = states.shape[:-2]
    n = states.shape[-2]
    if n == 0:
        raise ValueError("robot_centric needs at least one human slot (padded or real)")
    own = states[..., 0, :SELF_DIM]
    humans = states[..., SELF_DIM:].reshape(*lead, n * HUMAN_FEATURES)
    return np.concatenate([own, humans, mask.astype(np.float32)], axis=-1)


def goal_bearing(obs: Any) -> np.ndarray:
    """World-frame angle from the robot to its goal (rad), per observation."""
    robot = np.asarray(as_dict_obs(obs)["robot"], dtype=np.float64)
    return np.arctan2(robot[..., 6] - robot[..., 1], robot[..., 5] - robot[..., 0])


def fitted_view(obs: Any, num_slots: int) -> tuple[np.ndarray, np.ndarray]:
    """``(robot_centric(o), goal_bearing(o))`` of an env observation ``o`` (either layout, one
    or a batch, any number of human slots) re-laid on ``num_slots`` human slots
    (:func:`socnav_envs.observations.fit_crowd_slots`): what a policy trained with
    ``num_slots`` slots sees. Always batched: ``(B, observation_size(num_slots))`` and ``(B,)``.
    """
    o = as_dict_obs(obs)
    if o["robot"].ndim == 1:
        rows = [o]
    else:
        rows = [{k: v[i] for k, v in o.items()} for i in range(o["robot"].shape[0])]
    fitted = [fit_crowd_slots(row, num_slots) for row in rows]
    stacked = {k: np.stack([f[k] for f in fitted]) for k in fitted[0]}
    return robot_centric(stacked), goal_bearing(stacked)


def to_world_action(action: Any, bearing: Any) -> np.ndarray:
    """Goal-frame action index(es) -> the env's world-frame ``Discrete(80)`` index(es).

    Speed level ``k = a // 16`` is kept; heading ``2π(a mod 16)/16`` from the goal direction
    becomes the world heading nearest to ``bearing + 2π(a mod 16)/16``.
    """
    a = np.asarray(action)
    if not np.issubdtype(a.dtype, np.integer) or np.any((a < 0) | (a >= NUM_ACTIONS)):
        raise ValueError(f"goal-frame action {action!r} must be an int in [0, {NUM_ACTIONS - 1}]")
    speed, heading = np.divmod(a.astype(np.int64), NUM_HEADINGS)
    step = 2 * np.pi / NUM_HEADINGS
    world = np.round(np.asarray(bearing) / step).astype(np.int64) + heading
    return speed * NUM_HEADINGS + np.mod(world, NUM_HEADINGS)


def to_goal_action(action: Any, bearing: Any) -> np.ndarray:
    """World-frame ``Discrete(80)`` index(es) -> the goal-frame index(es) that
    :func:`to_world_action` maps back to them (its exact inverse on the env's action table)."""
    a = np.asarray(action)
    if not np.issubdtype(a.dtype, np.integer) or np.any((a < 0) | (a >= NUM_ACTIONS)):
        raise ValueError(f"world action {action!r} must be an int in [0, {NUM_ACTIONS - 1}]")
    speed, heading = np.divmod(a.astype(np.int64), NUM_HEADINGS)
    step = 2 * np.pi / NUM_HEADINGS
    goal = heading - np.round(np.asarray(bearing) / step).astype(np.int64)
    return speed * NUM_HEADINGS + np.mod(goal, NUM_HEADINGS)


class RobotCentric(gym.Wrapper):
    """An env of the family (holonomic, discrete actions) seen in the goal frame: observations
    :func:`robot_centric`, actions goal-frame indices (:func:`to_world_action`).

    Args:
        env: a ``SocNavEnv`` (any observation layout) with ``Discrete(80)`` actions.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        if not isinstance(env.action_space, spaces.Discrete) or env.action_space.n != NUM_ACTIONS:
            raise ValueError(
                f"RobotCentric needs the holonomic Discrete({NUM_ACTIONS}) action space, got "
                f"{env.action_space} (use the default action_type='discrete', kinematics "
                "'holonomic')"
            )
        self.num_slots = int(env.unwrapped.num_slots)
        size = observation_size(self.num_slots)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (size,), np.float32)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._bearing = 0.0

    def _view(self, obs: Any) -> np.ndarray:
        self._bearing = float(goal_bearing(obs))
        return robot_centric(obs)

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        return self._view(obs), info

    def step(self, action: Any):
        world = int(to_world_action(np.asarray(action).reshape(()), self._bearing))
        obs, reward, terminated, truncated, info = self.env.step(world)
        return self._view(obs), reward, terminated, truncated, info
