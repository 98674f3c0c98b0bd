"""Controllers: turn an observation into an action, given a model (MPC) or not (random)."""
