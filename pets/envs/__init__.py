"""Hand-written environments, registered with gymnasium on import of ``pets``."""

import gymnasium

CARTPOLE_SWINGUP_ID = "pets/CartpoleSwingup-v0"

if CARTPOLE_SWINGUP_ID not in gymnasium.registry:
    gymnasium.register(
        id=CARTPOLE_SWINGUP_ID,
        entry_point="pets.envs.cartpole_swingup:CartpoleSwingupEnv",
        max_episode_steps=200,
    )

CARTPOLE_PILCO_ID = "pets/CartpolePilco-v0"

if CARTPOLE_PILCO_ID not in gymnasium.registry:
    gymnasium.register(
        id=CARTPOLE_PILCO_ID,
        entry_point="pets.envs.cartpole_pilco:CartpolePilcoEnv",
        max_episode_steps=40,
    )
