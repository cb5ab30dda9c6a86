"""Registers `reinead/ObjectOrbit-v0` with Gymnasium when `reinead` is imported.

The entry points are strings, so registering imports neither torch nor the renderer.
`gym.make(ENV_ID, **kwargs)` builds `EmbodiedEnv`, and `gym.make_vec(ENV_ID, num_envs=N,
vectorization_mode="vector_entry_point")` builds `EmbodiedVectorEnv`. The horizon is the
environment's own (`OrbitDynamics.horizon`), so no TimeLimit is declared here.
"""

import gymnasium as gym

ENV_ID = "reinead/ObjectOrbit-v0"


def register() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="reinead.env:EmbodiedEnv",
                     vector_entry_point="reinead.env:EmbodiedVectorEnv")
