"""Gymnasium environments. Importing this package registers ``NaoImitation-v0``.

The environment module itself (MuJoCo, pinocchio, the controller) loads only when
``gymnasium.make("NaoImitation-v0")`` builds one.
"""

from gymnasium.envs.registration import register, registry

ENV_ID = "NaoImitation-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="nao_imitation_env.envs.nao_imitation:NaoImitationEnv")

__all__ = ["ENV_ID"]
