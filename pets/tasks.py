"""Task registry: a gymnasium id with its kwargs, and the pure, batched functions PETS needs.

A task tells the dynamics model how to present observations to the network
(``obs_preprocess``, e.g. sin/cos of angles) and tells the planner what a transition is worth
(``reward_fn``), whether it ends the episode (``termination_fn``) and which states are unsafe
(``constraints``, see ``pets.constraints``). All functions are pure and batched over a leading
dimension ``N``.

Safe-exploration variants (``*_wall``, ``*_safe``) use the same env id as their plain task with
an env kwarg that turns the constraint on in the env (it then ends the trial on a violation
and reports ``info["violation"]``); the plain tasks are unchanged.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from pets.constraints import BoxConstraint, box_violated, box_violation, check_constraints, violation_termination
from pets.envs import CARTPOLE_PILCO_ID, CARTPOLE_SWINGUP_ID, DOUBLE_PENDULUM_ID

Tensor = torch.Tensor
RewardFn = Callable[[Tensor, Tensor, Tensor], Tensor]
"""(obs [N, obs_dim], action [N, act_dim], next_obs [N, obs_dim]) -> reward [N]."""
TerminationFn = Callable[[Tensor, Tensor, Tensor], Tensor]
"""(obs [N, obs_dim], action [N, act_dim], next_obs [N, obs_dim]) -> done [N] (bool)."""


class UnsupportedTaskError(ValueError):
    """A task PETS cannot run: an unknown id, a discrete action space, a non-vector observation."""


@dataclass(frozen=True)
class Task:
    name: str
    env_id: str
    reward_fn: RewardFn | None
    """None: the dynamics model learns the reward."""
    termination_fn: TerminationFn | None = None
    """None: the task never terminates (planning then skips the bookkeeping)."""
    obs_preprocess: Callable[[Tensor], Tensor] = lambda obs: obs
    """obs [..., obs_dim] -> network input features [..., feature_dim]."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    angles: tuple[int, ...] = ()
    """Observation entries that are angles (moment matching augments the state with their sin and cos)."""
    saturating_cost: tuple[Tensor, Tensor] | None = None
    """PILCO's cost ``1 - exp(-(z - t)^T W (z - t) / 2)`` as ``(t, W)`` over the state augmented
    by sin, cos of ``angles`` (``[obs, sin, cos]``); None: the task has no analytic cost."""
    start_distribution: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    """The env's start state as (mean, std) per observation entry, where it is known (PILCO's
    policy search starts from it); None: estimated from the trials' first observations."""
    positions: tuple[int, ...] = ()
    """Observation entries that are generalised positions ``q`` (m or rad), for models with
    mechanical structure (``pets.models.vin``); empty: the task declares none."""
    velocities: tuple[int, ...] = ()
    """The entries of their time derivatives ``q_dot``, in the order of ``positions``. Which
    positions are angles comes from ``angles``."""
    static_obs: tuple[int, ...] = ()
    """Observation entries constant within an episode (a goal): not predicted, kept as they are."""
    wrappers: tuple[Callable[[gym.Env], gym.Env], ...] = ()
    """Applied in order after ``gym.make`` (e.g. to flatten dict observations)."""
    constraints: tuple[BoxConstraint, ...] = ()
    """Box constraints ``(obs index, lower or None, upper or None)`` on the state (``pets.constraints``);
    the env of a constrained task ends a trial on a violation and reports ``info["violation"]``."""
    reward_after_termination: float = 0.0
    """Reward the planner counts for each step of the horizon after a predicted termination. 0
    suits rewards for staying alive; a cost task that ends on a violation sets its worst reward,
    so that ending the trial early is no way out of the cost."""

    def __post_init__(self):
        check_constraints(self.constraints)

    def violation(self, obs: Tensor) -> Tensor:
        """How far ``obs [..., obs_dim]`` lies outside the constraints ``[...]`` (0 inside)."""
        return box_violation(obs, self.constraints)

    def violated(self, obs: Tensor) -> Tensor:
        """Whether ``obs [..., obs_dim]`` breaks a constraint, bool ``[...]``."""
        return box_violated(obs, self.constraints)

    def make_env(self, **kwargs: Any) -> gym.Env:
        env = gym.make(self.env_id, **(self.env_kwargs | kwargs))
        for wrapper in self.wrappers:
            env = wrapper(env)
        return env


# --- cart-pole swing-up ----------------------------------------------------------------------
CARTPOLE_POLE_LENGTH = 0.6  # m; must match pets/envs/cartpole_swingup.xml
CARTPOLE_ACTION_COST = 0.01


def swingup_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """exp(-|tip - (0, l)|^2 / l^2) - 0.01 |a|^2 on ``next_obs [N, 4]``, ``action [N, 1]``."""
    x, theta = next_obs[..., 0], next_obs[..., 1]
    tip_x = x - CARTPOLE_POLE_LENGTH * torch.sin(theta)
    tip_z = -CARTPOLE_POLE_LENGTH * torch.cos(theta)
    distance_sq = tip_x**2 + (tip_z - CARTPOLE_POLE_LENGTH) ** 2
    return torch.exp(-distance_sq / CARTPOLE_POLE_LENGTH**2) - CARTPOLE_ACTION_COST * (
        action**2
    ).sum(-1)


def cartpole_preprocess(obs: Tensor) -> Tensor:
    """[x, theta, x_dot, theta_dot] -> [sin theta, cos theta, x, x_dot, theta_dot]."""
    theta = obs[..., 1:2]
    return torch.cat([torch.sin(theta), torch.cos(theta), obs[..., :1], obs[..., 2:]], dim=-1)



# --- gymnasium MuJoCo tasks -------------------------------------------------------------------
# The constants are those of the gymnasium v5 envs (dt = frame_skip x timestep); the tests
# check every reward and termination function against the env on real transitions.
HALFCHEETAH_DT = 0.05
HOPPER_DT = 0.008


def _sin_cos_at(obs: Tensor, index: int, drop: int | None = None) -> Tensor:
    """Replace ``obs[..., index]`` (an angle) by its sin and cos; optionally drop ``obs[..., drop]``."""
    keep = [i for i in range(obs.shape[-1]) if i not in (index, drop)]
    angle = obs[..., index:index + 1]
    return torch.cat([obs[..., keep], torch.sin(angle), torch.cos(angle)], dim=-1)


def halfcheetah_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """Forward velocity (x is observation 0) minus 0.1 |a|^2."""
    return (next_obs[..., 0] - obs[..., 0]) / HALFCHEETAH_DT - 0.1 * (action**2).sum(-1)


def planar_walker_preprocess(obs: Tensor) -> Tensor:
    """For [x, z, pitch, ...] observations (half-cheetah, hopper): drop the root x (the dynamics
    do not depend on it) and replace the root pitch by its sin and cos."""
    return _sin_cos_at(obs, index=2, drop=0)


def hopper_healthy(obs: Tensor) -> Tensor:
    """obs = [x, z, pitch, joints(3), velocities(6)]: z > 0.7, |pitch| < 0.2, |state| < 100."""
    z, pitch = obs[..., 1], obs[..., 2]
    return (z > 0.7) & (pitch.abs() < 0.2) & (obs[..., 2:].abs() < 100).all(-1)


def hopper_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    forward = (next_obs[..., 0] - obs[..., 0]) / HOPPER_DT
    return forward + hopper_healthy(next_obs).to(forward.dtype) - 1e-3 * (action**2).sum(-1)


def hopper_termination(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    return ~hopper_healthy(next_obs)


def pusher_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """obs[14:17] arm tip, [17:20] object, [20:23] goal."""
    tip, puck, goal = next_obs[..., 14:17], next_obs[..., 17:20], next_obs[..., 20:23]
    return (-torch.linalg.vector_norm(puck - goal, dim=-1)
            - 0.5 * torch.linalg.vector_norm(puck - tip, dim=-1)
            - 0.1 * (action**2).sum(-1))


def reacher_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """obs[8:10] is fingertip - target (the bodies share their height)."""
    return -torch.linalg.vector_norm(next_obs[..., 8:10], dim=-1) - (action**2).sum(-1)


def inverted_pendulum_termination(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    return ~torch.isfinite(next_obs).all(-1) | (next_obs[..., 1].abs() > 0.2)


def inverted_pendulum_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    return (~inverted_pendulum_termination(obs, action, next_obs)).to(next_obs.dtype)


class GoalObservation(gym.ObservationWrapper):
    """Flattens a goal-conditioned dict observation to ``[observation, desired_goal]``."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        spaces = env.observation_space
        size = spaces["observation"].shape[0] + spaces["desired_goal"].shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([observation["observation"], observation["desired_goal"]])


FETCH_REACH_THRESHOLD = 0.05  # m; gymnasium-robotics' distance_threshold


def fetch_reach_distance(obs: Tensor) -> Tensor:
    """Gripper (observation 0:3) to goal (the last 3 entries) in metres."""
    return torch.linalg.vector_norm(obs[..., :3] - obs[..., -3:], dim=-1)


FETCH_REACH_FEATURES = [0, 1, 2, 5, 6, 7, 10, 11, 12]


def fetch_reach_preprocess(obs: Tensor) -> Tensor:
    """Gripper position and velocity, and the goal. FetchReach blocks the gripper, so its finger
    state and velocity (observation 3-4 and 8-9) are constant: as inputs they would only amplify
    prediction noise (their spread in the data is ~1e-6)."""
    return obs[..., FETCH_REACH_FEATURES]


def fetch_reach_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """The dense variant of the env's reward: minus the gripper's distance to the goal."""
    return -fetch_reach_distance(next_obs)


def _register_robotics() -> None:
    # Its import prints a notice about the Adroit tasks' rewards to stderr; pets has no Adroit task.
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)


# --- the PILCO cart-pole ----------------------------------------------------------------------
PILCO_POLE_LENGTH, PILCO_COST_WIDTH = 0.5, 0.25  # m; must match pets/envs/cartpole_pilco.*
PILCO_WALL = -0.7  # m; Kamthe & Deisenroth's wall: the cart stays at x >= -0.7 (passed to the env)
PILCO_WALL_CONSTRAINTS: tuple[BoxConstraint, ...] = ((0, PILCO_WALL, None),)


def pilco_cartpole_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """Minus PILCO's saturating cost of the tip's distance from upright, on ``next_obs [N, 4]``."""
    x, theta = next_obs[..., 0], next_obs[..., 1]
    dx = x - PILCO_POLE_LENGTH * torch.sin(theta)
    dz = -PILCO_POLE_LENGTH * torch.cos(theta) - PILCO_POLE_LENGTH
    return -(1 - torch.exp(-(dx**2 + dz**2) / (2 * PILCO_COST_WIDTH**2)))


def _tip_cost(pole_length: float, width: float) -> tuple[Tensor, Tensor]:
    """(t, W) on ``z = [x, theta, x_dot, theta_dot, sin theta, cos theta]``: the tip is ``C z``
    with ``C = [[1, 0, 0, 0, -l, 0], [0, 0, 0, 0, 0, -l]]`` and ``C t = (0, l)`` (upright)."""
    C = torch.zeros(2, 6, dtype=torch.float64)
    C[0, 0], C[0, 4], C[1, 5] = 1.0, -pole_length, -pole_length
    target = torch.tensor([0.0, torch.pi, 0.0, 0.0, 0.0, -1.0], dtype=torch.float64)
    return target, C.T @ C / width**2


# --- gymnasium's Pendulum-v1, as a state with an angle --------------------------------------
PENDULUM_LENGTH, PENDULUM_COST_WIDTH, PENDULUM_MAX_TORQUE = 1.0, 0.5, 2.0  # m, m, N m (Pendulum-v1's l, max_torque)


class PendulumAngleObservation(gym.ObservationWrapper):
    """Pendulum-v1's observation ``[cos, sin, theta_dot]`` -> ``[theta, theta_dot]`` with theta the
    env's own angle (0 upright), which it integrates without wrapping: a model of the state then
    sees no 2 pi jumps, and sin/cos of it are what the GP and the policy take."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.asarray(self.env.unwrapped.state, dtype=np.float64).copy()


def pendulum_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """Pendulum-v1's reward on ``obs [N, 2]`` (the state acted in) and the clipped torque:
    ``-(wrap(theta)^2 + 0.1 theta_dot^2 + 0.001 u^2)``."""
    theta, theta_dot = obs[..., 0], obs[..., 1]
    wrapped = torch.remainder(theta + torch.pi, 2 * torch.pi) - torch.pi
    torque = action[..., 0].clamp(-PENDULUM_MAX_TORQUE, PENDULUM_MAX_TORQUE)
    return -(wrapped**2 + 0.1 * theta_dot**2 + 0.001 * torque**2)


def _pendulum_tip_cost() -> tuple[Tensor, Tensor]:
    """(t, W) on ``z = [theta, theta_dot, sin theta, cos theta]``: the tip ``l (sin, cos)`` scored
    against the top ``(0, l)`` with width 0.5 m."""
    C = torch.zeros(2, 4, dtype=torch.float64)
    C[0, 2], C[1, 3] = PENDULUM_LENGTH, PENDULUM_LENGTH
    target = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    return target, C.T @ C / PENDULUM_COST_WIDTH**2


# --- the PILCO double pendulum -----------------------------------------------------------------
DOUBLE_PENDULUM_LINK, DOUBLE_PENDULUM_COST_WIDTH = 0.5, 0.5  # m; must match pets/envs/double_pendulum.*
DOUBLE_PENDULUM_ANGLE_LIMIT = 1.25 * math.pi
"""rad: the safe variant keeps the inner link within 225 degrees of hanging either way, so it
may reach upright (+-pi) from either side and overshoot it by 45 degrees, but never turn a
full revolution (on a real rig, the cable to the outer motor would wind up)."""
DOUBLE_PENDULUM_CONSTRAINTS: tuple[BoxConstraint, ...] = (
    (0, -DOUBLE_PENDULUM_ANGLE_LIMIT, DOUBLE_PENDULUM_ANGLE_LIMIT),)


def double_pendulum_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """Minus PILCO's saturating cost of the tip's distance from upright (0, 1 m), on
    ``next_obs [N, 4] = [theta1, theta2 (relative), theta1_dot, theta2_dot]``."""
    theta1, outer = next_obs[..., 0], next_obs[..., 0] + next_obs[..., 1]
    dx = -DOUBLE_PENDULUM_LINK * (torch.sin(theta1) + torch.sin(outer))
    dz = -DOUBLE_PENDULUM_LINK * (torch.cos(theta1) + torch.cos(outer)) - 2 * DOUBLE_PENDULUM_LINK
    return -(1 - torch.exp(-(dx**2 + dz**2) / (2 * DOUBLE_PENDULUM_COST_WIDTH**2)))


def double_pendulum_preprocess(obs: Tensor) -> Tensor:
    """[theta1, theta2, theta1_dot, theta2_dot] -> [sin, cos theta1, sin, cos theta2, theta1_dot, theta2_dot]."""
    angles = obs[..., :2]
    return torch.cat([torch.stack([torch.sin(angles), torch.cos(angles)], -1).flatten(-2), obs[..., 2:]], dim=-1)


TASKS: dict[str, Task] = {
    "cartpole_swingup": Task(
        name="cartpole_swingup",
        env_id=CARTPOLE_SWINGUP_ID,
        reward_fn=swingup_reward,
        obs_preprocess=cartpole_preprocess,
        angles=(1,),
        positions=(0, 1),
        velocities=(2, 3),
        saturating_cost=_tip_cost(CARTPOLE_POLE_LENGTH, CARTPOLE_POLE_LENGTH),
    ),
    # The same swing-up at PILCO's control period of 0.1 s (5 physics steps of 0.02 s, not 2).
    "cartpole_swingup_10hz": Task(
        name="cartpole_swingup_10hz",
        env_id=CARTPOLE_SWINGUP_ID,
        env_kwargs={"frame_skip": 5},
        reward_fn=swingup_reward,
        obs_preprocess=cartpole_preprocess,
        angles=(1,),
        positions=(0, 1),
        velocities=(2, 3),
        saturating_cost=_tip_cost(CARTPOLE_POLE_LENGTH, CARTPOLE_POLE_LENGTH),
        start_distribution=((0.0,) * 4, (0.1,) * 4),
    ),
    "cartpole_pilco": Task(
        name="cartpole_pilco",
        env_id=CARTPOLE_PILCO_ID,
        reward_fn=pilco_cartpole_reward,
        obs_preprocess=cartpole_preprocess,
        angles=(1,),
        positions=(0, 1),
        velocities=(2, 3),
        saturating_cost=_tip_cost(PILCO_POLE_LENGTH, PILCO_COST_WIDTH),
        start_distribution=((0.0,) * 4, (0.1,) * 4),
    ),
    # Pendulum-v1 starts anywhere: theta ~ U(-pi, pi), theta_dot ~ U(-1, 1) (these are their stds).
    "pendulum": Task(
        name="pendulum",
        env_id="Pendulum-v1",
        reward_fn=pendulum_reward,
        obs_preprocess=lambda obs: torch.cat([torch.sin(obs[..., :1]), torch.cos(obs[..., :1]), obs[..., 1:]], -1),
        angles=(0,),
        positions=(0,),
        velocities=(1,),
        saturating_cost=_pendulum_tip_cost(),
        start_distribution=((0.0, 0.0), (float(np.pi / np.sqrt(3)), float(1 / np.sqrt(3)))),
        wrappers=(PendulumAngleObservation,),
    ),
    "cartpole_pilco_wall": Task(  # the same env with the wall on: crossing it ends the trial
        name="cartpole_pilco_wall",
        env_id=CARTPOLE_PILCO_ID,
        reward_fn=pilco_cartpole_reward,
        termination_fn=violation_termination(PILCO_WALL_CONSTRAINTS),
        obs_preprocess=cartpole_preprocess,
        env_kwargs={"wall": PILCO_WALL},
        angles=(1,),
        positions=(0, 1),
        velocities=(2, 3),
        saturating_cost=_tip_cost(PILCO_POLE_LENGTH, PILCO_COST_WIDTH),
        start_distribution=((0.0,) * 4, (0.1,) * 4),
        constraints=PILCO_WALL_CONSTRAINTS,
        reward_after_termination=-1.0,  # the cost's maximum: hitting the wall is no escape
    ),
    "double_pendulum": Task(
        name="double_pendulum", env_id=DOUBLE_PENDULUM_ID, reward_fn=double_pendulum_reward,
        obs_preprocess=double_pendulum_preprocess, angles=(0, 1), positions=(0, 1), velocities=(2, 3),
    ),
    "double_pendulum_safe": Task(  # the inner link's angle limited: crossing it ends the trial
        name="double_pendulum_safe", env_id=DOUBLE_PENDULUM_ID, reward_fn=double_pendulum_reward,
        termination_fn=violation_termination(DOUBLE_PENDULUM_CONSTRAINTS),
        obs_preprocess=double_pendulum_preprocess, angles=(0, 1), positions=(0, 1), velocities=(2, 3),
        env_kwargs={"angle_limit": DOUBLE_PENDULUM_ANGLE_LIMIT},
        constraints=DOUBLE_PENDULUM_CONSTRAINTS, reward_after_termination=-1.0,
    ),
    "halfcheetah": Task(
        name="halfcheetah", env_id="HalfCheetah-v5", reward_fn=halfcheetah_reward,
        obs_preprocess=planar_walker_preprocess,
        env_kwargs={"exclude_current_positions_from_observation": False},
    ),
    "hopper": Task(
        name="hopper", env_id="Hopper-v5", reward_fn=hopper_reward, termination_fn=hopper_termination,
        obs_preprocess=planar_walker_preprocess,
        env_kwargs={"exclude_current_positions_from_observation": False},
    ),
    "pusher": Task(name="pusher", env_id="Pusher-v5", reward_fn=pusher_reward),
    "reacher": Task(name="reacher", env_id="Reacher-v5", reward_fn=reacher_reward),
    "inverted_pendulum": Task(
        name="inverted_pendulum", env_id="InvertedPendulum-v5", reward_fn=inverted_pendulum_reward,
        termination_fn=inverted_pendulum_termination,
    ),
    "fetch_reach": Task(
        name="fetch_reach", env_id="FetchReach-v4", reward_fn=fetch_reach_reward,
        obs_preprocess=fetch_reach_preprocess, static_obs=(10, 11, 12),
        env_kwargs={"reward_type": "dense"}, wrappers=(GoalObservation,),
    ),
}


def flatten_dict_observation(env: gym.Env) -> gym.Env:
    """Goal dicts become ``[observation, desired_goal]``; other dicts are flattened; boxes stay."""
    space = env.observation_space
    if isinstance(space, gym.spaces.Dict):
        if {"observation", "desired_goal"} <= set(space.spaces):
            return GoalObservation(env)
        return gym.wrappers.FlattenObservation(env)
    return env


def get_task(name: str) -> Task:
    """A built-in task by name, or a task with learned reward for any other gymnasium id."""
    if name in TASKS:
        if TASKS[name].env_id.startswith("Fetch"):
            _register_robotics()
        return TASKS[name]
    if name not in gym.registry:
        _register_robotics()  # gymnasium-robotics ids register only on import
    if name not in gym.registry:
        raise UnsupportedTaskError(f"unknown task {name!r}: neither a built-in task ({', '.join(sorted(TASKS))}) "
                       "nor a registered gymnasium id")
    warnings.warn(f"task {name!r} has no built-in reward function: the dynamics model learns the reward "
                  "(and, with model.learn_termination=true, the termination) from the data", stacklevel=2)
    return Task(name=name.replace("/", "_"), env_id=name, reward_fn=None, wrappers=(flatten_dict_observation,))
