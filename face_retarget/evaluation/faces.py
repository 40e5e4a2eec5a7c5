"""EVALUATION.md's counterpart of the paper's Fig. 5: a person's expressions beside the robot's.

For each human take a few frames are chosen by one stated rule (FRAME_RULE): the take's
evaluated targets are cut into k equal segments in time, and from each the most expressive
frame is taken, the one with the largest sum of calibrated target over the robot's
blendshapes. Each row then shows three faces drawn by `face_retarget.view`:

- the person: the calibrated target;
- ours: the face's calibrated reading for our method's commands (closed loop, as in the tables);
- the best baseline on that take (lowest mean BD in its table) on the face, the same way.

Each face is titled with that frame's BD, so the picture and the numbers can be read together.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from face_retarget.data.livelink import read_livelink_csv
from face_retarget.evaluation.closed_loop import EvaluationResult, closed_loop, human_targets
from face_retarget.evaluation.methods import BASELINES, EvaluationContext, Method, build_methods
from face_retarget.evaluation.metrics import blendshape_distance
from face_retarget.face.backend import FaceBackend
from face_retarget.view import draw_face, face_geometry

FRAMES_PER_TAKE = 4
OURS = 'surrogate_adam'
FRAME_RULE = ('the take\'s evaluated targets (the same frames as its table) are cut into {k} '
              'equal segments in time, and from each the most expressive frame is shown: the one '
              'with the largest sum of calibrated target over the robot\'s blendshapes')


@dataclass(frozen=True)
class FacesFigure:
    """One take's Fig. 5: the PNG written and the frames it shows."""

    path: Path
    frames: np.ndarray            # indices into the take's evaluated targets
    baseline: str


def expressive_frames(targets: np.ndarray, k: int, shapes: Sequence[int] | None = None) -> np.ndarray:
    """FRAME_RULE: per each of k equal segments, the index of the largest sum of target."""
    targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    if k < 1:
        raise ValueError(f'k must be at least 1, got {k}')
    if targets.shape[0] == 0:
        raise ValueError('no targets to choose frames from')
    columns = np.arange(targets.shape[1]) if shapes is None else np.asarray(shapes)
    expression = targets[:, columns].sum(axis=1)
    bounds = np.linspace(0, targets.shape[0], min(k, targets.shape[0]) + 1).round().astype(int)
    return np.array([lo + int(np.argmax(expression[lo:hi])) for lo, hi in itertools.pairwise(bounds)])


def best_baseline(result: EvaluationResult) -> str:
    """The baseline with the lowest mean BD in a result (ValueError if it has none)."""
    present = [n for n in BASELINES if n in result.methods]
    if not present:
        raise ValueError(f'{result.label}: no baseline was evaluated')
    return min(present, key=lambda n: result.methods[n].bd.mean)


def plot_faces(
    path: str | Path, columns: Sequence[tuple[str, np.ndarray, np.ndarray | None]],
    frames: np.ndarray, targets: np.ndarray, shapes: np.ndarray, title: str = '',
) -> Path:
    """Rows of faces: one column per (label, rows (k, 52), BD source or None for the person)."""
    from matplotlib.figure import Figure

    rows = len(frames)
    fig = Figure(figsize=(2.2 * len(columns), 2.75 * rows + 0.4), dpi=90)
    if title:
        fig.suptitle(title, fontsize=10)
    for r in range(rows):
        for c, (label, faces, readings) in enumerate(columns):
            ax = fig.add_subplot(rows, len(columns), r * len(columns) + c + 1)
            text = f'{label}\nframe {int(frames[r])}'
            if readings is not None:
                bd = blendshape_distance(readings[r:r + 1], targets[r:r + 1], shapes)[0]
                text = f'{label}\nBD {bd:.2f}'
            draw_face(ax, face_geometry(faces[r]), text)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, metadata={'Software': None})
    return out


def take_faces(
    targets: np.ndarray, result: EvaluationResult, methods: Mapping[str, Method],
    backend: FaceBackend, robot_default: np.ndarray, shapes: np.ndarray, path: str | Path, *,
    frames: int = FRAMES_PER_TAKE, title: str = '',
) -> FacesFigure:
    """The figure for one take: its chosen frames, ours and the best baseline on the face.

    `methods` must hold OURS and the take's best baseline (best_baseline(result)).
    """
    idx = expressive_frames(targets, frames, shapes.tolist())
    baseline = best_baseline(result)
    chosen = np.asarray(targets, dtype=np.float64)[idx]
    columns: list[tuple[str, np.ndarray, np.ndarray | None]] = [('person (target)', chosen, None)]
    for label, name in ((f'ours: {OURS}', OURS), (f'best baseline: {baseline}', baseline)):
        reading = closed_loop(backend, methods[name](chosen), robot_default)
        columns.append((label, reading, reading))
    out = plot_faces(path, columns, idx, chosen, shapes, title)
    return FacesFigure(out, idx, baseline)


def human_take_faces(
    takes: Sequence[str | Path], results: Sequence[EvaluationResult], context: EvaluationContext,
    backend: FaceBackend, out_dir: Path, *, samples: int, frames: int = FRAMES_PER_TAKE,
) -> list[FacesFigure]:
    """evaluation/faces_<take>.png for each human take, from the takes' evaluation results."""
    robot = context.robot
    figures = []
    out_dir.mkdir(parents=True, exist_ok=True)
    for take, result in zip(takes, results):
        targets = human_targets(read_livelink_csv(take), samples=samples)
        methods = build_methods(context, [OURS, best_baseline(result)])
        figures.append(take_faces(
            targets, result, methods, backend, context.retargeter.robot_default,
            robot.blendshape_indices, out_dir / f'faces_{Path(take).stem}.png', frames=frames,
            title=f'{Path(take).name}: person, ours and the best baseline on the face '
                  f'({min(frames, len(targets))} most expressive of {len(targets)} evaluated '
                  'frames; single frames, no interval)'))
    return figures


def faces_section(figures: Sequence[FacesFigure], report_dir: Path) -> str:
    """The report's Markdown: the rule, then the figures."""
    k = len(figures[0].frames) if figures else FRAMES_PER_TAKE
    lines = [f'Frames chosen by one rule: {FRAME_RULE.format(k=k)}. Each row: the person '
             '(calibrated target), ours on the face (the face\'s calibrated reading for our '
             'commands, closed loop) and the take\'s best baseline (lowest mean BD) the same '
             'way; each robot face is titled with its BD. Faces drawn by face_retarget.view '
             '(the person\'s left on the right, as in a photograph).', '']
    for fig in figures:
        rel = os.path.relpath(fig.path.resolve(), report_dir.resolve())
        lines.append(f'![{fig.path.stem}]({rel})')
    return '\n'.join(lines)
