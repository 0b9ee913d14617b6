"""Aliasing at the policy's input: from the top camera, read through Chronos's frozen image encoder, the memory
tasks' aliased moments must not tell what the episode has to remember (eq. aliasing holds for the pixels, not
only for the sensors' readings that ``test_memory_tasks`` compares). ``benchmarks/camera_aliasing.py`` renders the
frames, computes the features and fits the held-out classifier (its docstring says how); here, at the cue frames
the classifier names the remembered variable (at least 90%: it sees what is in view), and at the aliased frames it
does no better than chance + MARGIN.
"""

import numpy as np
import pytest

from benchmarks import camera_aliasing

MARGIN = 0.15  # above chance: 2.7 standard deviations of a chance classifier's accuracy on 72 put-back samples
CUE_ACCURACY = 0.9


@pytest.fixture(scope="module")
def put_back():
    return camera_aliasing.put_back_accuracies(camera_aliasing.encoder())


@pytest.fixture(scope="module")
def swap():
    return camera_aliasing.swap_accuracies(camera_aliasing.encoder())


def test_the_classifier_reads_the_origin_where_it_is_in_view(put_back):
    assert put_back["cue"] >= CUE_ACCURACY


@pytest.mark.parametrize("frame", ["put_back", "window_first", "window_last"])
def test_put_back_origin_is_not_in_the_pixels_at_the_aliased_moments(put_back, frame):
    assert put_back[frame] <= 1 / 3 + MARGIN, f"origin read from the camera at {frame}: {put_back[frame]:.2f}"


def test_swap_layout_is_in_view_at_the_start_and_not_at_the_aliased_moments(swap):
    assert swap["cue"] >= CUE_ACCURACY
    assert swap["aliased"] <= 1 / 2 + MARGIN, f"layout read from the camera at the aliased moments: {swap['aliased']:.2f}"


def test_maze_goal_is_in_view_while_shown_and_not_once_hidden():
    """8 seeds (24 episodes) keep it short: the benchmark's 24 seeds measured the same (results/camera_aliasing.md)."""
    maze = camera_aliasing.maze_accuracies(camera_aliasing.encoder(), seeds=range(100, 108))
    assert maze["cue"] >= CUE_ACCURACY
    for frame in ["hidden", "before_turn"]:
        assert maze[frame] <= 1 / 3 + MARGIN, f"goal read from the camera at {frame}: {maze[frame]:.2f}"


def test_held_out_accuracy_is_chance_on_noise_and_perfect_on_a_visible_label():
    """The classifier itself: a label-dependent pattern is read from held-out seeds, noise is not."""
    rng = np.random.default_rng(0)
    seeds = np.repeat(np.arange(24), 3)
    labels = np.tile(np.arange(3), 24)
    noise = rng.normal(size=(72, 500))
    assert camera_aliasing.held_out_accuracy(noise, labels, seeds) <= 1 / 3 + MARGIN
    visible = noise + rng.normal(size=(3, 500))[labels]
    assert camera_aliasing.held_out_accuracy(visible, labels, seeds) == 1.0
