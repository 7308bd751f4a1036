"""A Stable-Baselines3 ``SubprocVecEnv`` whose workers build the next episode while they wait.

SB3's vectorised environments step in lockstep: each step waits for the slowest worker. A
``NaoImitation-v0`` reset simulates the stand and the preroll (a hundred control ticks, some fifty
steps' worth of work), and SB3 resets an environment inside the step that ended its episode, so
in a plain ``SubprocVecEnv`` every worker waits whenever one of them resets.

In :class:`PrefetchingSubprocVecEnv` a worker that has waited :data:`IDLE_GRACE_S` for its next
command calls its environment's
:meth:`~nao_imitation_env.envs.nao_imitation.NaoImitationEnv.prepare_next_episode` (one simulated
tick per call) until the command arrives; the reset at the end of the episode then only finishes
what is left. Those are the long waits: for another worker's reset, and for the policy update
between two rollouts. In the short waits between two steps of a rollout a tick would only delay
the next step, so none is begun there. The episodes are the same bit for bit as in
``SubprocVecEnv`` (same draws, same ticks; only when the work is done changes), so training is
too. Environments without ``prepare_next_episode`` run as in ``SubprocVecEnv``.

The workers speak ``SubprocVecEnv``'s command protocol (``step``, ``reset``, ``env_method``,
``get_attr``, ...), so every ``VecEnv`` method and wrapper (``VecNormalize``) works unchanged.
Needs the ``train`` extra (stable-baselines3).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env import SubprocVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper

#: How long a worker waits for its next command before it builds the next episode, s: longer
#: than the wait between two steps of a rollout (the slowest worker's step, the policy's forward
#: pass), shorter than a reset.
IDLE_GRACE_S = 0.003


def _step(env: gym.Env, action: Any, last_reset_info: dict[str, Any]):
    """SB3's step: a finished episode's last observation goes into ``info`` and the
    environment resets at once. Returns the reply and the reset info to send from now on."""
    observation, reward, terminated, truncated, info = env.step(action)
    done = terminated or truncated
    info["TimeLimit.truncated"] = truncated and not terminated
    if done:
        info["terminal_observation"] = observation
        observation, last_reset_info = env.reset()
    return (observation, reward, done, info, last_reset_info), last_reset_info


def _has_attr(env: gym.Env, name: str) -> bool:
    try:
        env.get_wrapper_attr(name)
    except AttributeError:
        return False
    return True


def _answer(env: gym.Env, cmd: str, data: Any) -> Any:
    """The reply to every command but ``step`` and ``close``."""
    if cmd == "reset":
        seed, options = data
        return env.reset(seed=seed, **({"options": options} if options else {}))
    if cmd == "render":
        return env.render()
    if cmd == "get_spaces":
        return env.observation_space, env.action_space
    if cmd == "env_method":
        name, args, kwargs = data
        return env.get_wrapper_attr(name)(*args, **kwargs)
    if cmd == "get_attr":
        return env.get_wrapper_attr(data)
    if cmd == "has_attr":
        return _has_attr(env, data)
    if cmd == "set_attr":
        setattr(env, data[0], data[1])
        return None
    if cmd == "is_wrapped":
        return is_wrapped(env, data)
    raise NotImplementedError(f"PrefetchingSubprocVecEnv worker: unknown command {cmd!r}")


def _worker(remote: Connection, parent_remote: Connection, env_fn: CloudpickleWrapper) -> None:
    """One worker process: answer commands; between them, build the next episode."""
    parent_remote.close()
    env = env_fn.var()
    prepare: Callable[[], bool] | None = getattr(env.unwrapped, "prepare_next_episode", None)
    reset_info: dict[str, Any] = {}
    try:
        while True:
            if prepare is not None and not remote.poll(IDLE_GRACE_S):
                while not remote.poll() and prepare():
                    pass
            cmd, data = remote.recv()
            if cmd == "close":
                env.close()
                remote.close()
                return
            if cmd == "step":
                reply, reset_info = _step(env, data, reset_info)
            else:
                reply = _answer(env, cmd, data)
                if cmd == "reset":
                    reset_info = reply[1]
            remote.send(reply)
    except (EOFError, KeyboardInterrupt):  # the parent has gone
        return


class PrefetchingSubprocVecEnv(SubprocVecEnv):
    """``SubprocVecEnv`` (one process per environment) whose workers build each next episode
    in their idle time. Same arguments: ``env_fns``, one factory per environment, and
    ``start_method`` (default ``forkserver`` where there is one, else ``spawn``)."""

    def __init__(
        self, env_fns: list[Callable[[], gym.Env]], start_method: str | None = None
    ) -> None:
        # Not SubprocVecEnv.__init__: it starts SB3's own worker.
        self.waiting = False
        self.closed = False
        if start_method is None:
            available = mp.get_all_start_methods()
            start_method = "forkserver" if "forkserver" in available else "spawn"
        ctx = mp.get_context(start_method)
        pipes = [ctx.Pipe() for _ in env_fns]
        self.remotes = tuple(parent for parent, _ in pipes)
        self.work_remotes = tuple(child for _, child in pipes)
        self.processes = []
        for (parent, child), env_fn in zip(pipes, env_fns, strict=True):
            process = ctx.Process(
                target=_worker, args=(child, parent, CloudpickleWrapper(env_fn)), daemon=True
            )
            process.start()
            self.processes.append(process)
            child.close()
        self.remotes[0].send(("get_spaces", None))
        observation_space, action_space = self.remotes[0].recv()
        VecEnv.__init__(self, len(env_fns), observation_space, action_space)
