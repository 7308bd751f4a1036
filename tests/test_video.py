"""A short offscreen video renders the robot beside the human stick figure (real MuJoCo GL).

Rendering runs in a fresh Python process: MuJoCo picks its GL backend when first imported, and
this test process has imported it already. Without a working backend the test fails, saying
why, unless NAO_IMITATION_SKIP_VIDEO=1.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import PROJECT_ROOT, file_size_limit

DEMO_TAKE = PROJECT_ROOT / "mocap" / "demo" / "both_arms_raise.mvnx"

SCRIPT = textwrap.dedent(
    """
    import json, sys
    from nao_imitation_env.evaluation.video import prefer_headless_gl
    prefer_headless_gl()
    from nao_imitation_env.control.state import JointCommand
    from nao_imitation_env.evaluation.video import VideoRecorder
    from nao_imitation_env.human.mvnx import read_mvnx
    from nao_imitation_env.transport.mujoco_sim import MujocoTransport

    take_path, out = sys.argv[1], sys.argv[2]
    take = read_mvnx(take_path)
    sim = MujocoTransport()
    video = VideoRecorder(sim.model, out, sim.control_period_s, fps=25, width=320, height=240)
    stand = sim.nao.stand_joints_rad()
    # The 6 s take at 2x in 3 s: the figure raises both arms (up at 1.25 to 1.75 s) and lowers
    # them, while the robot stands.
    for _ in range(150):
        sim.send(JointCommand(sim.time_s, stand))
        sim.wait_next_tick()
        frame = take.frame_at(take.start_s + 2.0 * sim.time_s)
        video.add(sim.data, frame, sim.ground_truth().com_world_m[:2])
    video.close()
    print(json.dumps({"frames": video.frames, "fps": video.fps}))
    """
)


def render_video(tmp_path) -> tuple[dict, object]:
    out = tmp_path / "clip.mp4"
    env = dict(os.environ)
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(DEMO_TAKE), str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=PROJECT_ROOT,
    )
    if result.returncode != 0:
        reason = result.stderr.strip().splitlines()[-1] if result.stderr.strip() else "no output"
        if os.environ.get("NAO_IMITATION_SKIP_VIDEO") == "1":
            pytest.skip(f"video rendering unavailable (NAO_IMITATION_SKIP_VIDEO=1): {reason}")
        pytest.fail(
            "offscreen rendering failed; install libegl1 or libosmesa6 (MUJOCO_GL=egl/osmesa) "
            f"or set NAO_IMITATION_SKIP_VIDEO=1 to skip. Error: {reason}"
        )
    return json.loads(result.stdout.strip().splitlines()[-1]), out


def orange_mask(image: np.ndarray) -> np.ndarray:
    """Pixels of the stick figure's colour (orange: high red, medium green, low blue)."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > 180) & (g > 80) & (g < 200) & (b < 110)


def orange_pixels(image: np.ndarray) -> int:
    return int(np.count_nonzero(orange_mask(image)))


def test_short_video_shows_the_robot_and_the_moving_human_figure(tmp_path):
    info, path = render_video(tmp_path)
    assert info["fps"] == pytest.approx(25.0)
    assert info["frames"] == 75  # 3 s at 25 frames per second
    assert path.stat().st_size > 10_000
    import imageio.v2 as imageio

    frames = [np.asarray(f) for f in imageio.get_reader(str(path))]
    assert len(frames) == info["frames"]
    first, arms_up = frames[0], frames[37]  # 1.5 s: take time 3 s
    assert first.shape == (240, 320, 3)
    for image in (first, arms_up):
        assert image.std() > 20.0, "a blank (uniform) frame"
        assert orange_pixels(image) > 50, "no stick figure in the frame"
    # The robot (light grey) is in view: many bright, unsaturated pixels.
    grey = (first.min(axis=2) > 170) & (first.max(axis=2) - first.min(axis=2) < 25)
    assert np.count_nonzero(grey) > 500
    # With its arms up the figure reaches higher in the image (smaller row index).
    top_first = np.nonzero(orange_mask(first))[0].min()
    top_up = np.nonzero(orange_mask(arms_up))[0].min()
    assert top_up < top_first - 5, "the figure's hands did not go up"


def test_a_video_that_cannot_be_finished_is_an_error_after_the_record(tmp_path):
    """A full disk while ffmpeg writes: ``run`` prints the episode's record, then one error
    line, and exits 1, instead of calling a broken file a video."""
    render_video(tmp_path)  # skips or fails here, saying why, without a GL backend
    out = tmp_path / "cut.mp4"
    result = subprocess.run(
        [sys.executable, "-m", "nao_imitation_env.cli", "run", str(DEMO_TAKE), "--speed", "3",
         "--json", "--video", str(out)],
        capture_output=True, text=True, timeout=300, cwd=PROJECT_ROOT,
        preexec_fn=file_size_limit(20_000),
    )  # fmt: skip
    assert result.returncode == 1
    record = json.loads(result.stdout)
    assert record["take"] == "both_arms_raise" and not record["fell"]
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith(f"nao-imitate run: error: {out}: the video is incomplete (")
    assert "is the disk full?" in last and "Traceback" not in result.stderr
