"""nao-imitation: real-time imitation of human motion by the NAO V5 humanoid, with balance."""

__version__ = "0.1.0"
