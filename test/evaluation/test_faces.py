"""Fig. 5's counterpart: frames chosen by the stated rule, ours and the best baseline drawn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from support import SHARED
from support.speed_helpers import quick_model

from face_retarget.data.dataset import load_collections
from face_retarget.data.livelink import read_livelink_csv
from face_retarget.evaluation.closed_loop import evaluate_methods, human_targets, model_split
from face_retarget.evaluation.faces import (
    best_baseline,
    expressive_frames,
    faces_section,
    human_take_faces,
)
from face_retarget.evaluation.methods import build_methods
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.solver.retargeter import load_retargeter

TAKE = SHARED / 'data' / 'human-arkit' / 'alex_rom_3.csv'


def test_expressive_frames_follow_the_rule() -> None:
    targets = np.zeros((10, 52))
    targets[[1, 4, 9], 0] = [0.5, 0.9, 0.2]
    targets[6, 3] = 0.95                       # a shape left out of `shapes` does not count
    assert expressive_frames(targets, 2).tolist() == [4, 6]
    assert expressive_frames(targets, 2, shapes=[0]).tolist() == [4, 9]
    assert expressive_frames(targets, 20).tolist() == list(range(10))   # no more than frames
    with pytest.raises(ValueError, match='at least 1'):
        expressive_frames(targets, 0)
    with pytest.raises(ValueError, match='no targets'):
        expressive_frames(np.zeros((0, 52)), 3)


def test_faces_of_a_take_on_a_tiny_model(tmp_path: Path) -> None:
    model_path, bag = quick_model(tmp_path, samples=300, epochs=3, hidden=16)
    retargeter = load_retargeter(model_path)
    retargeter.steps = 20
    split = model_split(retargeter, load_collections([bag]))
    robot = retargeter.robot
    face = make_virtual_face(robot, seed=5)
    targets = human_targets(read_livelink_csv(TAKE), samples=24)
    methods = build_methods(split.context, ['nearest_neighbour', 'linear_regression',
                                            'surrogate_adam'])
    result = evaluate_methods(methods, targets, face, robot, retargeter.robot_default,
                              split.weights, label='take')
    figures = human_take_faces([TAKE], [result], split.context, face, tmp_path / 'plots',
                               samples=24, frames=3)
    assert len(figures) == 1
    figure = figures[0]
    assert figure.path == tmp_path / 'plots' / 'faces_alex_rom_3.png'
    expected = expressive_frames(targets, 3, robot.blendshape_indices)
    assert figure.frames.tolist() == expected.tolist()
    assert figure.baseline == best_baseline(result) == min(
        ('nearest_neighbour', 'linear_regression'), key=lambda n: result.methods[n].bd.mean)
    image = imread(figure.path)
    assert image.shape[0] > image.shape[1] > 400      # three rows of three faces
    section = faces_section(figures, tmp_path)
    assert 'largest sum of calibrated target' in section and '3 equal segments' in section
    assert '](plots/faces_alex_rom_3.png)' in section
