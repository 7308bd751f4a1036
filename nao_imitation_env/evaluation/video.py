"""Offscreen video of an episode: the simulated NAO beside a stick figure of the human reference.

Rendering uses MuJoCo's :class:`mujoco.Renderer` (OpenGL without a window: ``MUJOCO_GL=egl``
or ``osmesa``; MuJoCo reads the variable when it is first imported, so a program that renders
must set it before that: :func:`prefer_headless_gl`). The human is drawn as capsules between
MVN segment origins, added to the rendered scene as extra geoms (the same geoms go into the
interactive viewer's ``user_scn``). Videos are written as H.264 MP4 by imageio-ffmpeg (the
``video`` extra).

The stick figure maps an MVN world point ``p`` to the simulation world as
``s R_z(-yaw_0) (p - o_0) + offset``: ``o_0`` the pelvis of the first frame (on the floor),
``yaw_0`` its heading, ``s`` the ratio of NAO's hip height to the human's (a single scale, for
display only: the controller scales segment-wise), ``offset`` beside the robot's start.
"""

from __future__ import annotations

import math
import os
import platform
import sys
from pathlib import Path

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.segments import JOINTS, segment_index

#: NAO's hip height in ``stand``: torso origin (0.333 m) minus HipOffsetZ (0.085 m).
NAO_HIP_HEIGHT_M = 0.248
#: Where the figure stands relative to the robot's start, world m (to the robot's right).
FIGURE_OFFSET_M = np.array([0.0, -0.45, 0.0])
_FIGURE_RGBA = np.array([0.95, 0.55, 0.15, 1.0], dtype=np.float32)
_HEAD_RGBA = np.array([0.95, 0.75, 0.35, 1.0], dtype=np.float32)
_LIMB_RADIUS_M = 0.008
#: Geoms the figure adds: one capsule per MVN joint and a head sphere.
FIGURE_GEOMS = len(JOINTS) + 1


class VideoError(NaoImitationError):
    """Offscreen rendering or video writing is not available (GL backend, imageio-ffmpeg)."""


def prefer_headless_gl() -> None:
    """Choose EGL for MuJoCo's offscreen rendering when nothing else was chosen.

    Effective only before ``mujoco`` is first imported and without a display (Linux); an
    explicit ``MUJOCO_GL`` is always kept."""
    if "mujoco" in sys.modules or "MUJOCO_GL" in os.environ:
        return
    if platform.system() == "Linux" and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def make_renderer(model, width: int, height: int):
    """A :class:`mujoco.Renderer`, or :class:`VideoError` saying why offscreen GL failed."""
    import mujoco

    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # GL errors surface as several exception types
        backend = os.environ.get("MUJOCO_GL", "(unset: glfw, needs a display)")
        raise VideoError(
            f"offscreen rendering is not available with MUJOCO_GL={backend}: {exc}. "
            "Install an OpenGL backend (apt install libegl1 or libosmesa6) and set "
            "MUJOCO_GL=egl or MUJOCO_GL=osmesa before starting Python."
        ) from exc


class StickFigure:
    """Places a human reference beside the robot and draws it into a MuJoCo scene."""

    def __init__(self, first_frame: HumanFrame, robot_start_xy_m: np.ndarray) -> None:
        pos = np.asarray(first_frame.positions_world_m, dtype=float)
        pelvis = segment_index("Pelvis")
        floor_z = float(pos[:, 2].min())
        hip_height = float(pos[pelvis, 2]) - floor_z
        self.scale = NAO_HIP_HEIGHT_M / hip_height if hip_height > 0.05 else 0.3
        w, x, y, z = first_frame.orientations_wxyz[pelvis]
        # Heading of the pelvis x axis (R[:, 0] projected on the floor).
        yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
        c, s = math.cos(-yaw), math.sin(-yaw)
        self._rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._origin = np.array([pos[pelvis, 0], pos[pelvis, 1], floor_z])
        self.offset_m = FIGURE_OFFSET_M + np.array([robot_start_xy_m[0], robot_start_xy_m[1], 0.0])
        self._parents = np.array([p for _, p, _ in JOINTS])
        self._children = np.array([c for _, _, c in JOINTS])
        self._head = segment_index("Head")
        self._eye = np.eye(3).reshape(9)

    def points_world_m(self, frame: HumanFrame) -> np.ndarray:
        """(23, 3) segment origins of ``frame`` where the figure draws them, simulation world."""
        p = np.asarray(frame.positions_world_m, dtype=float) - self._origin
        return self.scale * p @ self._rot.T + self.offset_m

    def add_to_scene(self, scene, frame: HumanFrame) -> None:
        """Append the figure's geoms to an ``mjvScene`` (after ``update_scene``)."""
        import mujoco

        if scene.ngeom + FIGURE_GEOMS > scene.maxgeom:
            return  # no room: draw the robot alone rather than fail the video
        pts = self.points_world_m(frame)
        size = np.zeros(3)
        for parent, child in zip(self._parents, self._children, strict=True):
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                geom, mujoco.mjtGeom.mjGEOM_CAPSULE, size, pts[parent], self._eye, _FIGURE_RGBA
            )
            mujoco.mjv_connector(
                geom, mujoco.mjtGeom.mjGEOM_CAPSULE, _LIMB_RADIUS_M, pts[parent], pts[child]
            )
            scene.ngeom += 1
        head = scene.geoms[scene.ngeom]
        radius = 0.09 * self.scale
        centre = pts[self._head] + np.array([0.0, 0.0, radius])
        mujoco.mjv_initGeom(
            head, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0, 0]), centre, self._eye,
            _HEAD_RGBA,
        )  # fmt: skip
        scene.ngeom += 1

    def centre_xy_m(self) -> np.ndarray:
        return self.offset_m[:2].copy()


def side_by_side_camera(robot_xy_m: np.ndarray, figure_xy_m: np.ndarray):
    """A free camera in front of the robot looking at the middle between it and the figure."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    mid = 0.5 * (np.asarray(robot_xy_m, dtype=float) + np.asarray(figure_xy_m, dtype=float))
    cam.lookat[:] = [mid[0], mid[1], 0.25]
    cam.distance = 1.6
    cam.azimuth = 160.0  # in front of the robot (which faces +x), slightly to its left
    cam.elevation = -12.0
    return cam


class VideoRecorder:
    """Renders ticks of an episode into an MP4 at ``fps`` frames per second.

    Args:
        model: the ``MjModel`` being simulated.
        path: output file (``.mp4``).
        control_period_s: seconds per control tick; every ``round(1 / (fps T))``-th tick is drawn.
        fps: frame rate of the video.
        width, height: pixels (multiples of 16 for H.264).
    """

    def __init__(
        self,
        model,
        path: str | os.PathLike,
        control_period_s: float,
        fps: float = 25.0,
        width: int = 640,
        height: int = 480,
    ) -> None:
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401  (the writer needs its ffmpeg binary)
        except ImportError as exc:
            raise VideoError(
                f"writing videos needs imageio and imageio-ffmpeg ({exc}); "
                "install them with: pip install 'nao-imitation[video]'"
            ) from exc
        self.path = Path(path)
        self.every = max(1, round(1.0 / (fps * control_period_s)))
        self.fps = 1.0 / (self.every * control_period_s)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise VideoError(f"cannot write a video to {self.path}: {exc.strerror}") from exc
        self.renderer = make_renderer(model, width, height)
        try:
            self._writer = imageio.get_writer(
                str(self.path), fps=self.fps, codec="libx264", quality=7, macro_block_size=16
            )
        except Exception as exc:
            self.renderer.close()
            raise VideoError(f"cannot write a video to {self.path}: {exc}") from exc
        self._figure: StickFigure | None = None
        self._tick = 0
        self.frames = 0

    def add(self, data, human_frame: HumanFrame | None, robot_xy_m: np.ndarray) -> None:
        """Offer one tick: rendered if it falls on the video's frame rate."""
        tick = self._tick
        self._tick += 1
        if tick % self.every:
            return
        image = self.render(data, human_frame, robot_xy_m)
        self._writer.append_data(image)
        self.frames += 1

    def render(self, data, human_frame: HumanFrame | None, robot_xy_m: np.ndarray) -> np.ndarray:
        """(height, width, 3) uint8 image of the robot and, if given, the human figure."""
        if human_frame is not None and self._figure is None:
            self._figure = StickFigure(human_frame, robot_xy_m)
        figure_xy = robot_xy_m + FIGURE_OFFSET_M[:2] if self._figure is None else None
        if self._figure is not None:
            figure_xy = self._figure.centre_xy_m()
        camera = side_by_side_camera(robot_xy_m, figure_xy)
        self.renderer.update_scene(data, camera=camera)
        if self._figure is not None and human_frame is not None:
            self._figure.add_to_scene(self.renderer.scene, human_frame)
        return self.renderer.render()

    def close(self) -> None:
        """Finish the MP4 file, free the GL context, and read the file back: a video that
        ffmpeg could not finish (a full disk) raises :class:`VideoError` instead of passing for
        a good one."""
        try:
            self._writer.close()
        finally:
            self.renderer.close()
        import imageio_ffmpeg

        try:
            readable, _ = imageio_ffmpeg.count_frames_and_secs(str(self.path))
        except (RuntimeError, OSError):
            readable = 0
        if readable != self.frames:
            raise VideoError(
                f"{self.path}: the video is incomplete ({readable} of {self.frames} frames "
                "readable; is the disk full?)"
            )
