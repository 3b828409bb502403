"""The episode loop as a Gymnasium environment: learn alpha's adaptation with any Gymnasium-speaking library.

    import gymnasium as gym
    import cbfsac_cli.gym  # registers cbfsac/AlphaAdapt-v0
    env = gym.make("cbfsac/AlphaAdapt-v0", controller="mpc", worlds="train")

See `AlphaAdaptationEnv` for the spaces, the reward and `info`.
"""

from __future__ import annotations

import gymnasium

from cbfsac_cli.gym.env import AlphaAdaptationEnv

ENV_ID = "cbfsac/AlphaAdapt-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="cbfsac_cli.gym.env:AlphaAdaptationEnv")

__all__ = ["ENV_ID", "AlphaAdaptationEnv"]
