"""Hand-written environments, registered with gymnasium on import of ``pets``."""

import gymnasium

CARTPOLE_SWINGUP_ID = "pets/CartpoleSwingup-v0"
CARTPOLE_PILCO_ID = "pets/CartpolePilco-v0"
DOUBLE_PENDULUM_ID = "pets/DoublePendulum-v0"

for env_id, entry_point, steps in (
    (CARTPOLE_SWINGUP_ID, "pets.envs.cartpole_swingup:CartpoleSwingupEnv", 200),
    (CARTPOLE_PILCO_ID, "pets.envs.cartpole_pilco:CartpolePilcoEnv", 40),
    (DOUBLE_PENDULUM_ID, "pets.envs.double_pendulum:DoublePendulumEnv", 30),
):
    if env_id not in gymnasium.registry:
        gymnasium.register(id=env_id, entry_point=entry_point, max_episode_steps=steps)
