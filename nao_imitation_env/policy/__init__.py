"""The residual policy: its observation and its runners, shared by envs, evaluation and deploy.

- :mod:`.observation`: the observation of ``NaoImitation-v0`` from what the robot measures and
  what the controller plans (:class:`Observer`), and the action's scaling;
- :mod:`.mlp`: a trained policy as plain arrays (``policy.npz``) and its numpy forward pass
  (no torch, nothing unpickled);
- :mod:`.export`: an SB3 model to ``policy.npz`` + ``policy.json`` (needs the ``train`` extra);
- :mod:`.runner`: a policy and an observer as one callable per tick.
"""

from nao_imitation_env.policy.errors import PolicyError

__all__ = ["PolicyError"]
