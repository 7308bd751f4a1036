"""The stand-in NAO subprocess for tests: see :mod:`nao_imitation_env.standin.process`."""

from nao_imitation_env.standin.process import StandinProcess

__all__ = ["StandinProcess"]
