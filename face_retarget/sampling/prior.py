"""A human prior for active collection: calibrated targets from Live Link Face takes.

The prior says which faces retargeting will be asked for, so that collection can spend its
samples there. Only takes meant for learning may be used: the workplace's `alex_rom_4.csv` and
its Live Link packets are held out for evaluation, and are refused here by name.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from face_retarget.data.livelink import LiveLinkFormatError, read_livelink_csv
from face_retarget.evaluation.closed_loop import human_targets
from face_retarget.live.calibration import CalibrationError

# Held out for evaluation (the project's rule): never learnt from, a prior included.
HELD_OUT_TAKES = ('alex_rom_4.csv',)
HELD_OUT_FOLDERS = ('livelink',)
MAX_PRIOR_FRAMES = 100_000


class PriorError(ValueError):
    """A prior file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class HumanPrior:
    """Calibrated targets (N, 52) of the prior takes, and what they came from."""

    targets: NDArray[np.float64]
    sources: tuple[str, ...]          # file names
    fingerprint: str                  # of the files' bytes, to refuse a changed prior on resume


def check_prior_path(path: Path) -> None:
    """PriorError for a file held out for evaluation or one that is not a CSV take."""
    if path.name in HELD_OUT_TAKES or any(part in HELD_OUT_FOLDERS for part in path.parts[:-1]):
        raise PriorError(f'{path}: held out for evaluation (alex_rom_4.csv and the Live Link '
                         'packets are never learnt from); a prior may use alex_rom_3.csv')
    if path.suffix.lower() != '.csv':
        raise PriorError(f'{path}: not a Live Link Face take (expected a .csv export)')


def load_prior(paths: Sequence[str | Path]) -> HumanPrior:
    """Every frame after each take's calibration second, calibrated on that second."""
    if not paths:
        raise PriorError('no prior takes given')
    targets, names = [], []
    digest = hashlib.sha256()
    for raw in paths:
        path = Path(raw)
        check_prior_path(path)
        try:
            recording = read_livelink_csv(path)
            frames = human_targets(recording, samples=MAX_PRIOR_FRAMES)
        except LiveLinkFormatError as exc:
            raise PriorError(f'not a Live Link Face take: {exc}') from None
        except (CalibrationError, ValueError) as exc:
            text = str(exc)
            raise PriorError(text if text.startswith(str(path)) else f'{path}: {text}') from None
        digest.update(path.read_bytes())
        targets.append(frames)
        names.append(path.name)
    return HumanPrior(np.concatenate(targets), tuple(names), digest.hexdigest()[:16])
