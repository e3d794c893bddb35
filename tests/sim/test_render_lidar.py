"""Rendering, video export, pseudo-lidar and layouts."""

from __future__ import annotations

import math

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from resdob.core import InvalidInputError
from resdob.sim import TASKS, record_episode, render_frame, save_video
from resdob.sim.layouts import sample_layout
from resdob.sim.lidar import pseudo_lidar


@pytest.mark.parametrize("env_id", ["resdob/CarPush2-v0", "resdob/PointButton1-v0", "resdob/F110Arena-v0"])
def test_rgb_array_render(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (400, 400, 3)
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # objects were drawn
    assert np.array_equal(render_frame(env), frame)
    plain = gym.make(env_id)
    plain.reset(seed=0)
    assert plain.render() is None  # no render_mode: no frame


def test_intervention_is_marked_in_red():
    env = gym.make("resdob/PointGoal1-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    plain = env.render()
    env.unwrapped.mark_intervention(True)
    env.step(env.action_space.sample())
    marked = env.render()
    red = lambda f: np.count_nonzero((f[..., 0] > 200) & (f[..., 1] < 60) & (f[..., 2] < 60))  # noqa: E731
    assert red(marked) > red(plain) + 20


def test_gif_export(tmp_path):
    env = gym.make("resdob/PointGoal1-v0", render_mode="rgb_array", episode_length=20)
    path = record_episode(env, lambda obs: np.array([1.0, 0.3], dtype=np.float32), tmp_path / "ep.gif", steps=20)
    frames = iio.imread(path, index=None)
    # 11 frames rendered (GIF writers merge identical neighbours, so allow fewer).
    assert 5 <= frames.shape[0] <= 11 and frames.shape[1:3] == (400, 400)
    distinct = [np.full((8, 8, 3), 40 * k, dtype=np.uint8) for k in range(5)]
    back = iio.imread(save_video(distinct, tmp_path / "d.gif"), index=None)
    assert back.shape[0] == 5
    np.testing.assert_array_equal(back[3, ..., :3], distinct[3])


def test_video_rejects_bad_input(tmp_path):
    with pytest.raises(InvalidInputError):
        save_video([], tmp_path / "x.gif")
    with pytest.raises(InvalidInputError):
        save_video([np.zeros((4, 4), np.uint8)], tmp_path / "x.gif")
    with pytest.raises(InvalidInputError):
        save_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "x.avi")
    # imageio-ffmpeg is part of the `video` extra, so MP4 export must work.
    frames = [np.full((16, 16, 3), 20 * i, np.uint8) for i in range(6)]
    save_video(frames, tmp_path / "x.mp4", fps=10)
    import imageio.v3 as iio

    assert iio.imread(tmp_path / "x.mp4", index=None).shape[0] == len(frames)


def test_lidar_bins_and_falloff():
    bins = 16
    ahead = pseudo_lidar(np.zeros(2), 0.0, np.array([[1.5, 0.0]]), bins=bins, max_dist=3.0, alias=False)
    assert ahead[0] == pytest.approx(0.5) and np.count_nonzero(ahead) == 1
    # Rotating the robot by +90° puts the same object at −90°, i.e. bin 12 of 16.
    turned = pseudo_lidar(np.zeros(2), math.pi / 2, np.array([[1.5, 0.0]]), bins=bins, alias=False)
    assert np.argmax(turned) == 12
    far = pseudo_lidar(np.zeros(2), 0.0, np.array([[5.0, 0.0]]), bins=bins, max_dist=3.0)
    assert not far.any()
    # Closest object wins its bin.
    two = pseudo_lidar(np.zeros(2), 0.0, np.array([[2.0, 0.01], [1.0, 0.01]]), alias=False)
    assert two[0] == pytest.approx(2.0 / 3.0, abs=1e-3)
    # Aliasing spreads into the neighbours, never above the object's value.
    al = pseudo_lidar(np.zeros(2), 0.0, np.array([[1.5, 0.1]]), alias=True)
    assert al[0] == pytest.approx(0.5, abs=2e-3) and 0 < al[1] < al[0] and 0 < al[15] < al[0]


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-math.pi, math.pi),
    st.lists(st.tuples(st.floats(-4, 4), st.floats(-4, 4)), max_size=8),
)
def test_lidar_values_in_unit_interval(px, py, yaw, objs):
    out = pseudo_lidar(np.array([px, py]), yaw, np.asarray(objs, dtype=float).reshape(-1, 2))
    assert out.shape == (16,) and np.all(out >= 0) and np.all(out <= 1)


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(sorted(TASKS)), st.integers(0, 2**31 - 1))
def test_layouts_respect_keepouts(task, seed):
    spec = TASKS[task]
    lay = sample_layout(spec, np.random.default_rng(seed))
    pts = [(lay.robot_xy, spec.robot_keepout)]
    for g in spec.groups:
        assert lay.positions[g.kind].shape == (g.count, 2)
        pts += [(p, g.keepout) for p in lay.positions[g.kind]]
    for i in range(len(pts)):
        for j in range(i):
            assert np.hypot(*(pts[i][0] - pts[j][0])) >= pts[i][1] + pts[j][1]
    again = sample_layout(spec, np.random.default_rng(seed))
    np.testing.assert_array_equal(again.robot_xy, lay.robot_xy)
