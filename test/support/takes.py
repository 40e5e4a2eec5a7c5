"""Live Link Face takes written for tests: a still first second (the calibration), then motion."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from face_retarget.face.arkit import ARKIT_NAMES


def write_take(path: Path, seconds: float = 3.0, fps: float = 60.0, seed: int = 0) -> Path:
    """A CSV take in Live Link Face's layout: Timecode, BlendShapeCount, the 52 names."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fps)
    frames = np.full((n, len(ARKIT_NAMES)), 0.05)
    moving = np.arange(n) >= fps       # still for the first second
    frames[moving] += rng.uniform(0.0, 0.6, (int(moving.sum()), len(ARKIT_NAMES)))
    lines = ['Timecode,BlendShapeCount,' + ','.join(ARKIT_NAMES)]
    for k, row in enumerate(frames):
        s, f = divmod(k, int(fps))
        lines.append(f'00:00:{s:02d}:{f:02d}.000,{len(ARKIT_NAMES)},' + ','.join(f'{v:.4f}' for v in row))
    path.write_text('\n'.join(lines) + '\n')
    return path
