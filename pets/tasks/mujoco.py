"""gymnasium's MuJoCo tasks: half-cheetah and hopper (root x kept for the reward), pusher,
reacher, inverted pendulum, each with its reward (and termination) as a batched function."""

from __future__ import annotations

import torch

from pets.tasks.base import Task, Tensor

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


TASKS: dict[str, Task] = {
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
}
