"""The Gymnasium environment's frames (flexbench.envs.render) and its registration's metadata.

A frame is checked against geometry: the link drawn at angle theta appears at that angle about the
base, seen along the joint axis (the base at the image centre, theta = 0 straight down); the reference
ghost at theta_d. Headless (no display, MUJOCO_GL unset) the frame is drawn with EGL (.ci/run
installs Debian's libegl1, libegl-mesa0 and libgl1-mesa-dri).
"""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import flexbench.envs.arm_env  # noqa: E402,F401  (registers the ids)
from flexbench.envs import ENV_IDS, MAX_EPISODE_STEPS  # noqa: E402
from flexbench.envs.arm_env import ElasticArmEnv  # noqa: E402
from flexbench.envs.render import GHOST_RGBA, FrameRenderer  # noqa: E402
from flexbench.errors import ParameterError  # noqa: E402
from flexbench.loading import load_suite  # noqa: E402
from flexbench.scenario import Scenario  # noqa: E402


def _angle_of(mask: np.ndarray) -> float:
    """The angle about the image centre of the pixels of ``mask``, 0 straight down, positive to the left
    (the camera looks along +y: a positive rotation about y moves the tip towards -x, drawn on the left)."""
    ys, xs = np.nonzero(mask)
    h, w = mask.shape
    return float(np.arctan2(w / 2 - xs.mean(), ys.mean() - h / 2))


def _link_pixels(frame: np.ndarray) -> np.ndarray:
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (b > 100) & (b > r + 40)            # the link's blue (rgba 0.2 0.5 0.8), lit


@pytest.mark.parametrize("theta", [0.0, 0.7, -1.9, 2.8])
def test_the_link_is_drawn_at_its_angle(theta):
    env = ElasticArmEnv(Scenario(name="r", duration=0.05))
    r = FrameRenderer(env.plant.model, 240, 240)
    qpos = np.zeros(env.plant.model.nq)
    qpos[env.plant.arm.theta_qpos] = theta
    frame = r.render(qpos)
    r.close()
    assert frame.shape == (240, 240, 3) and frame.dtype == np.uint8
    link = _link_pixels(frame)
    assert link.sum() > 80                     # the 3 m rod: ~100 px long, a pixel or two wide
    assert abs(np.angle(np.exp(1j * (_angle_of(link) - theta)))) < 0.05


def test_rgb_array_through_make_moves_with_the_arm_and_shows_the_reference():
    env = gym.make("flexbench/SingleLink-v0", render_mode="rgb_array", width=320, height=240)
    env.reset(seed=0)
    u = env.unwrapped
    first = env.render()                        # through Gymnasium's passive checker
    assert first.shape == (240, 320, 3) and first.dtype == np.uint8
    for _ in range(1500):
        env.step(np.array([0.3], dtype=np.float32))
    frame = env.render()
    theta = float(u.plant.data.qpos[u.plant.arm.theta_qpos][0])
    theta_d = float(u.ref[1500, 0, 0])
    assert abs(theta - theta_d) > 0.3          # arm and reference apart: two rods to tell apart
    assert abs(np.angle(np.exp(1j * (_angle_of(_link_pixels(frame)) - theta)))) < 0.05
    # the ghost: grey (equal channels), translucent over black
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    grey = (np.abs(r - g) < 12) & (np.abs(g - b) < 12) & (r > 40) & ~_link_pixels(frame)
    ys, xs = np.nonzero(grey)
    keep = np.hypot(ys - 120, xs - 160) > 40       # off the rotor at the base
    assert keep.sum() > 100
    ghost_angle = float(np.arctan2(160 - xs[keep].mean(), ys[keep].mean() - 120))
    assert abs(np.angle(np.exp(1j * (ghost_angle - theta_d)))) < 0.05
    assert GHOST_RGBA[3] < 1
    assert not np.array_equal(first, frame)
    env.close()


def test_metadata_and_max_episode_steps_are_the_scenarios():
    for env_id, kwargs in ENV_IDS.items():
        env = gym.make(env_id)
        s = [x for x in load_suite(kwargs["suite"]).scenarios if x.name == kwargs["scenario_name"]][0]
        assert env.spec.max_episode_steps == MAX_EPISODE_STEPS[env_id] == s.n_steps
        assert env.unwrapped.metadata["render_fps"] == round(1 / s.control_period)
        assert set(type(env.unwrapped).metadata["render_modes"]) == {"human", "rgb_array"}
    env = ElasticArmEnv(Scenario(name="slow", duration=0.1, control_period=0.004))
    assert env.metadata["render_fps"] == 250 and ElasticArmEnv.metadata["render_fps"] == 1000


def test_human_needs_a_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ParameterError, match="render_mode='human' needs a display"):
        ElasticArmEnv(render_mode="human")
    assert ElasticArmEnv().metadata["render_modes"] == ["rgb_array"]     # what Gymnasium's checker tries
    monkeypatch.setenv("DISPLAY", ":99")              # a window opens only at the first render
    assert ElasticArmEnv(render_mode="human").render_mode == "human"
    assert ElasticArmEnv().metadata["render_modes"] == ["human", "rgb_array"]


def test_bad_render_arguments_are_one_line(monkeypatch):
    with pytest.raises(ParameterError, match="render_mode = 'video': must be None, 'human' or 'rgb_array'"):
        ElasticArmEnv(render_mode="video")
    with pytest.raises(ParameterError, match=r"width = 4000: must be a whole number of pixels in 1..640"):
        ElasticArmEnv(render_mode="rgb_array", width=4000)
    env = ElasticArmEnv(render_mode="rgb_array")
    env.reset(seed=0)
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(ParameterError, match="MUJOCO_GL = 'vulkan'"):
        env.render()
