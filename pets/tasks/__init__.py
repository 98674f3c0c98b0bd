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

import warnings

import gymnasium as gym

from pets.tasks import cartpole, mujoco, pendulum, robotics
from pets.tasks.base import RewardFn, Task, TerminationFn, UnsupportedTaskError
from pets.tasks.cartpole import (
    CARTPOLE_POLE_LENGTH,
    PILCO_POLE_LENGTH,
    PILCO_WALL,
    cartpole_preprocess,
    pilco_cartpole_reward,
    swingup_reward,
)
from pets.tasks.pendulum import (
    DOUBLE_PENDULUM_ANGLE_LIMIT,
    AbsoluteAngles,
    PendulumAngleObservation,
    double_pendulum_absolute_reward,
    double_pendulum_preprocess,
    double_pendulum_reward,
    pendulum_reward,
)
from pets.tasks.robotics import GoalObservation, _register_robotics, flatten_dict_observation

__all__ = ["CARTPOLE_POLE_LENGTH", "DOUBLE_PENDULUM_ANGLE_LIMIT", "PILCO_POLE_LENGTH", "PILCO_WALL", "TASKS",
           "AbsoluteAngles", "GoalObservation", "PendulumAngleObservation", "RewardFn", "Task", "TerminationFn",
           "UnsupportedTaskError", "cartpole_preprocess", "double_pendulum_absolute_reward",
           "double_pendulum_preprocess", "double_pendulum_reward", "get_task",
           "pendulum_reward", "pilco_cartpole_reward", "swingup_reward"]

TASKS: dict[str, Task] = cartpole.TASKS | pendulum.TASKS | mujoco.TASKS | robotics.TASKS
"""Every built-in task by name (one module per family)."""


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
