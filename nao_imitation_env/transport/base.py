"""The one interface between the controller loop and a robot.

A :class:`Transport` is MuJoCo (:mod:`.mujoco_sim`) or a real NAO over NAOqi (:mod:`.naoqi`).
The loop is::

    state = transport.read_state()
    command = controller.step(frame, state)
    transport.send(command)
    transport.wait_next_tick()

so nothing upstream knows whether it runs in simulation or on the robot.
"""

from __future__ import annotations

from typing import Protocol

from nao_imitation_env.control.state import JointCommand, RobotState


class Transport(Protocol):
    """A robot the controller can drive at a fixed control period."""

    control_period_s: float

    def read_state(self) -> RobotState:
        """Newest measurements (encoders, IMU, foot forces)."""
        ...

    def send(self, command: JointCommand) -> None:
        """Apply joint position targets (already limited by the controller's safety layer)."""
        ...

    def wait_next_tick(self) -> float:
        """Block until the next control tick (simulation: advance physics) and return its time."""
        ...

    def close(self) -> str | None:
        """Release the robot safely (hold pose or rest) and free resources; a robot's transport
        returns one sentence saying what it did."""
        ...
