"""A recorded take: every frame of an MVNX file as numpy arrays, plus its calibration and metadata.

All positions are in the MVN world frame of the recording (metres, z up, right-handed; the origin
differs between recordings). Quaternions are (w, x, y, z), segment to world. ``T`` is the number
of motion (``type="normal"``) frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nao_imitation_env.human import rotations
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.segments import JOINT_NAMES, NUM_JOINTS, NUM_SEGMENTS, SEGMENT_NAMES


@dataclass(frozen=True, eq=False)
class CalibrationPose:
    """A calibration pose of the subject (MVNX v4 ``identity``/``tpose``/``tpose-isb``,
    v3 ``npose``/``tpose``).

    Attributes:
        positions: (23, 3) segment origins, world frame, metres.
        orientations: (23, 4) unit quaternions (w, x, y, z), segment to world.
    """

    positions: np.ndarray
    orientations: np.ndarray


@dataclass(frozen=True)
class TakeMetadata:
    """What the file says about itself. Empty strings where the file says nothing.

    Attributes:
        mvnx_version: schema version of the ``<mvnx version>`` attribute (3 or 4).
        mvn_version: MVN software version (``<mvn version>``), e.g. "2018.0.3".
        mvn_build: MVN build string (``<mvn build>``).
        configuration: ``<subject configuration>``, e.g. "UpperBody"; "" if absent (full body).
        subject: ``<subject label>``.
        original_filename: ``<subject originalFilename>``: the .mvn file the export came from.
        comment: the file's ``<comment>`` text.
        recording_date: ``<subject recDate>`` as written (locale dependent, so not parsed).
        source: the path the take was read from ("" for takes built in memory).
        frame_elements: names of the per-frame elements of the file's first motion frame, in
            file order, including those the reader does not keep (sensor data, ergonomic angles).
    """

    mvnx_version: int = 4
    mvn_version: str = ""
    mvn_build: str = ""
    configuration: str = ""
    subject: str = ""
    original_filename: str = ""
    comment: str = ""
    recording_date: str = ""
    source: str = ""
    frame_elements: tuple[str, ...] = ()


def _check_shape(name: str, value: np.ndarray | None, shape: tuple[int, ...]) -> None:
    if value is not None and value.shape != shape:
        raise ValueError(f"Take.{name} must have shape {shape}, got {value.shape}")


@dataclass(frozen=True, eq=False)
class Take:
    """All motion frames of one recording.

    Attributes:
        frame_rate: nominal frame rate of the recording, Hz.
        times: (T,) frame times in seconds, strictly increasing (MVNX ``time`` attribute / 1000).
        segment_names: the 23 MVN segment names in MVN order.
        positions: (T, 23, 3) segment origins, world frame, metres.
        orientations: (T, 23, 4) unit quaternions (w, x, y, z), segment to world.
        joint_names: the 22 MVN joint names in MVN order (modern names, see JOINT_NAME_ALIASES).
        joint_angles: (T, 22, 3) MVN joint angles, ZXY Euler, radians; None if absent.
        com: (T, 3) centre of mass, world frame, metres; None if absent.
        foot_contacts: (T, 4) bool, left heel, left toe, right heel, right toe; None if absent.
        velocities: (T, 23, 3) segment linear velocities, world frame, m/s; None if absent.
        accelerations: (T, 23, 3) segment linear accelerations, world frame, m/s^2; None if absent.
        angular_velocities: (T, 23, 3) segment angular velocities, world frame, rad/s.
        angular_accelerations: (T, 23, 3) segment angular accelerations, world frame, rad/s^2.
        joint_angles_xzy: (T, 22, 3) the same joint rotations as XZY Euler, radians; None if absent.
        com_velocity: (T, 3) m/s, only in files with a 9-value ``centerOfMass``; else None.
        com_acceleration: (T, 3) m/s^2, likewise.
        calibration: calibration pose name -> :class:`CalibrationPose`.
        points: segment name -> point label -> (3,) offset in the segment frame, metres.
        metadata: :class:`TakeMetadata`.
        frame_indices: (T,) int, the file's ``index`` attribute of each frame (0..T-1 if absent).
    """

    frame_rate: float
    times: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    segment_names: tuple[str, ...] = SEGMENT_NAMES
    joint_names: tuple[str, ...] = JOINT_NAMES
    joint_angles: np.ndarray | None = None
    com: np.ndarray | None = None
    foot_contacts: np.ndarray | None = None
    velocities: np.ndarray | None = None
    accelerations: np.ndarray | None = None
    angular_velocities: np.ndarray | None = None
    angular_accelerations: np.ndarray | None = None
    joint_angles_xzy: np.ndarray | None = None
    com_velocity: np.ndarray | None = None
    com_acceleration: np.ndarray | None = None
    calibration: dict[str, CalibrationPose] = field(default_factory=dict)
    points: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    metadata: TakeMetadata = field(default_factory=TakeMetadata)
    frame_indices: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = int(np.shape(self.times)[0]) if np.ndim(self.times) == 1 else -1
        if n < 1:
            raise ValueError(f"Take.times must be 1-D, non-empty: {np.shape(self.times)}")
        if not np.all(np.diff(self.times) > 0.0):
            raise ValueError("Take.times must be strictly increasing")
        if not (np.isfinite(self.frame_rate) and self.frame_rate > 0.0):
            raise ValueError(f"Take.frame_rate must be positive, got {self.frame_rate}")
        if len(self.segment_names) != NUM_SEGMENTS or len(self.joint_names) != NUM_JOINTS:
            raise ValueError("Take needs 23 segment names and 22 joint names")
        _check_shape("positions", self.positions, (n, NUM_SEGMENTS, 3))
        _check_shape("orientations", self.orientations, (n, NUM_SEGMENTS, 4))
        for name in ("velocities", "accelerations", "angular_velocities", "angular_accelerations"):
            _check_shape(name, getattr(self, name), (n, NUM_SEGMENTS, 3))
        _check_shape("joint_angles", self.joint_angles, (n, NUM_JOINTS, 3))
        _check_shape("joint_angles_xzy", self.joint_angles_xzy, (n, NUM_JOINTS, 3))
        for name in ("com", "com_velocity", "com_acceleration"):
            _check_shape(name, getattr(self, name), (n, 3))
        _check_shape("foot_contacts", self.foot_contacts, (n, 4))
        if self.frame_indices is None:
            object.__setattr__(self, "frame_indices", np.arange(n))
        _check_shape("frame_indices", self.frame_indices, (n,))

    @property
    def num_frames(self) -> int:
        """Number of motion frames T."""
        return int(self.times.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame, seconds (0 for a single frame)."""
        return float(self.times[-1] - self.times[0])

    @property
    def start_s(self) -> float:
        """Time of the first frame, seconds."""
        return float(self.times[0])

    def frame(self, i: int) -> HumanFrame:
        """Frame ``i`` (negative indices count from the end) as a :class:`HumanFrame`."""
        n = self.num_frames
        if not -n <= i < n:
            raise IndexError(f"frame index {i} out of range for a take of {n} frames")
        i %= n
        return HumanFrame(
            time_s=float(self.times[i]),
            positions_world_m=self.positions[i],
            orientations_wxyz=self.orientations[i],
            joint_angles_rad=None if self.joint_angles is None else self.joint_angles[i],
            com_world_m=None if self.com is None else self.com[i],
            foot_contacts=None if self.foot_contacts is None else self.foot_contacts[i],
            sample=i,
        )

    def frame_at(self, t_s: float) -> HumanFrame:
        """The pose at take time ``t_s`` (on the :attr:`times` axis), interpolated.

        With ``t_i <= t < t_{i+1}`` and ``u = (t - t_i) / (t_{i+1} - t_i)``: positions, CoM and
        joint angles are ``(1-u) x_i + u x_{i+1}`` (joint angle differences wrapped to [-pi, pi)
        first, so an Euler angle crossing +-180 degrees takes the short way); orientations are
        ``slerp(q_i, q_{i+1}, u)``; foot contacts are those of frame i. ``t_s`` outside the take
        is clamped to the first or last frame. ``sample`` is i.
        """
        # The last answer is kept: a loop asks for one time twice (the observation's CoM
        # preview, then the next tick's frame). Frames are not modified by their users.
        memo = self.__dict__.get("_frame_at_memo")
        if memo is not None and memo[0] == t_s:
            return memo[1]
        frame = self._frame_at(t_s)
        object.__setattr__(self, "_frame_at_memo", (t_s, frame))  # frozen: not a field
        return frame

    def _frame_at(self, t_s: float) -> HumanFrame:
        if not math.isfinite(t_s):
            raise ValueError(f"frame_at needs a finite time, got {t_s}")
        times = self.times
        t = float(min(max(t_s, times[0]), times[-1]))  # np.clip of one number
        i = int(np.searchsorted(times, t, side="right")) - 1
        if i >= self.num_frames - 1:
            return self.frame(self.num_frames - 1)
        u = (t - times[i]) / (times[i + 1] - times[i])
        if u == 0.0:
            frame = self.frame(i)
            return frame
        joints = None
        if self.joint_angles is not None:
            a0 = self.joint_angles[i]
            joints = a0 + u * rotations.wrap_angle(self.joint_angles[i + 1] - a0)
        com = None
        if self.com is not None:
            com = (1.0 - u) * self.com[i] + u * self.com[i + 1]
        return HumanFrame(
            time_s=t,
            positions_world_m=(1.0 - u) * self.positions[i] + u * self.positions[i + 1],
            orientations_wxyz=rotations.slerp(self.orientations[i], self.orientations[i + 1], u),
            joint_angles_rad=joints,
            com_world_m=com,
            foot_contacts=None if self.foot_contacts is None else self.foot_contacts[i],
            sample=i,
        )

    def fields(self) -> list[str]:
        """Names of the per-frame arrays this take has (those that are not None)."""
        names = ["positions", "orientations"]
        optional = (
            "velocities",
            "accelerations",
            "angular_velocities",
            "angular_accelerations",
            "joint_angles",
            "joint_angles_xzy",
            "com",
            "com_velocity",
            "com_acceleration",
            "foot_contacts",
        )
        return names + [name for name in optional if getattr(self, name) is not None]
