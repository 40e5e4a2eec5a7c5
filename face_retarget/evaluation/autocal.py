"""Automatic calibration, measured (paper V-B's open problem: no calibration button).

`button` is the paper's: the neutral of the take's first second. `auto` streams the whole
take through `live.calibration.NeutralTracker` frame by frame, as the calibration node does
with `auto_neutral` and no neutral given: each evaluated frame is calibrated with the neutral
known at that moment, and frames before the first neutral are not retargeted (the robot holds
its rest pose). Both are scored against the same targets, the take's frames minus the button
neutral, so a neutral that is found late or drifts costs what it would cost a viewer.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from face_retarget.data.livelink import Recording
from face_retarget.evaluation.closed_loop import (
    DEFAULT_HUMAN_SAMPLES,
    button_calibration,
    evaluate_methods,
    take_interval,
)
from face_retarget.evaluation.methods import Method
from face_retarget.evaluation.metrics import DEFAULT_BLOCK_SECONDS, IntervalError, RatioCI
from face_retarget.face.arkit import calibrate
from face_retarget.face.backend import FaceBackend
from face_retarget.face.robot import RobotDescription
from face_retarget.live.calibration import CalibrationError, NeutralTracker

BUTTON = 'button'
AUTO = 'auto'
CALIBRATIONS = (BUTTON, AUTO)
GOAL_RATIO = 1.05       # issue 13: auto within 5% of button BD


class NoNeutralError(ValueError):
    """The tracker found no still moment in the take: there is nothing to calibrate with."""


@dataclass
class CalibratedTake:
    """A take's evaluated frames under one calibration."""

    calibration: str
    reference: np.ndarray       # (N, 52) frames - button neutral: what the face is scored on
    given: np.ndarray           # (N, 52) what the methods are asked to retarget
    retargeted: np.ndarray      # (N,) False where no neutral was known yet
    times: np.ndarray           # (N,) seconds
    first_neutral: float | None = None     # when the tracker first had a neutral (auto)
    updates: int = 0                       # how often it moved the neutral (auto)

    def describe(self) -> str:
        """One sentence for reports."""
        if self.calibration == BUTTON:
            return 'neutral from the take\'s first second (the paper\'s button)'
        missed = int((~self.retargeted).sum())
        return (f'neutral tracked on the fly (NeutralTracker, no neutral given): first neutral at '
                f'{self.first_neutral:.2f} s, {self.updates} update(s); {missed} of '
                f'{self.retargeted.size} evaluated frames came before it and were not '
                'retargeted (rest pose), scored against the button-calibrated targets')


def calibrated_take(recording: Recording, calibration: str,
                    samples: int = DEFAULT_HUMAN_SAMPLES,
                    tracker: NeutralTracker | None = None) -> CalibratedTake:
    """The take's evaluated frames calibrated by `calibration` ('button' or 'auto').

    NoNeutralError when `auto` finds no still moment (checked first: that is the answer for
    a take without one); CalibrationError (from the button) when the take's first second
    moved, since then there is no reference to score against.
    """
    if calibration not in CALIBRATIONS:
        raise ValueError(f'calibration must be one of {CALIBRATIONS}, got {calibration!r}')
    raw = recording.blendshapes
    if calibration == AUTO:
        tracker = tracker or NeutralTracker()
        # the neutral known once each frame has arrived, as a live node would have it
        known_at: list[np.ndarray | None] = []
        first: float | None = None
        updates = 0
        for k in range(len(raw)):
            if tracker.update(float(recording.times[k]), raw[k]):
                updates += 1
                first = float(recording.times[k]) if first is None else first
            known_at.append(tracker.neutral)
        if first is None:
            raise NoNeutralError(
                f'{recording.source or "the take"}: no neutral found by automatic calibration: '
                f'no still moment ({tracker.window} frames at {tracker.interval:g} s with '
                f'variance under {tracker.max_variance:g}) in {len(raw)} frames; nothing to '
                'calibrate with, so no numbers are reported')
    neutral, pick = button_calibration(recording, samples)
    reference = calibrate(raw[pick], neutral)
    times = recording.times[pick]
    if calibration == BUTTON:
        return CalibratedTake(BUTTON, reference, reference, np.ones(pick.size, dtype=bool), times)
    given = np.zeros_like(reference)
    known = np.zeros(pick.size, dtype=bool)
    for row, k in enumerate(pick):
        if (at := known_at[k]) is not None:
            given[row], known[row] = calibrate(raw[k], at), True
    if not known.any():
        raise NoNeutralError(
            f'{recording.source or "the take"}: no neutral found by automatic calibration '
            f'before its last evaluated frame (first at {first:.2f} s); no numbers are reported')
    return CalibratedTake(AUTO, reference, given, known, times, first, updates)


def calibration_study(
    methods: Mapping[str, Method], takes: Sequence[Recording], backend: FaceBackend,
    robot: RobotDescription, robot_default: np.ndarray, weights: np.ndarray, *,
    samples: int = DEFAULT_HUMAN_SAMPLES, block_seconds: float = DEFAULT_BLOCK_SECONDS,
) -> tuple[str, dict[str, Any]]:
    """(Markdown section, JSON): each take's BD with the button and with auto calibration.

    A take that cannot be scored (no still first second, no neutral found, too short for an
    interval) gets its reason in the table instead of numbers.
    """
    lines = ['| take | method | frames | BD, button | BD, auto | auto / button [paired 95% '
             'interval] | first neutral (auto) | frames not retargeted |',
             '| --- | --- | --- | --- | --- | --- | --- | --- |']
    data: dict[str, Any] = {'goal_ratio': GOAL_RATIO, 'rows': []}
    ratios: list[RatioCI] = []
    unmeasured: list[str] = []
    for take in takes:
        name = take.source.rsplit('/', 1)[-1] or 'take'
        measured, reasons = {}, []
        for calibration in CALIBRATIONS:   # each one's own answer, so the row gives both
            try:
                measured[calibration] = calibrated_take(take, calibration, samples)
            except CalibrationError as exc:
                reasons.append(f'the button refuses this {take.times[-1]:.1f} s take ({exc}), '
                               'so there is no reference to score either calibration against')
            except NoNeutralError as exc:   # the take by its name, as in the first column
                reasons.append(f'auto: {str(exc).replace(take.source, name)}')
        if not reasons:
            try:
                interval = take_interval(measured[BUTTON].times, block_seconds, name)
            except IntervalError as exc:
                reasons.append(str(exc))
        if reasons:
            reason = '; '.join(reasons)
            lines.append(f'| {name} | | {len(take.times)} | not measured: '
                         f'{reason.replace("|", "/")} | | | | |')
            data['rows'].append({'take': name, 'measured': False, 'reason': reason})
            unmeasured.append(name)
            continue
        results = {c: evaluate_methods(methods, t.reference, backend, robot, robot_default,
                                       weights, interval=interval, solve_targets=t.given,
                                       retargeted=t.retargeted)
                   for c, t in measured.items()}
        auto = measured[AUTO]
        for method in methods:
            button, automatic = results[BUTTON].methods[method], results[AUTO].methods[method]
            b, a = button.bd, automatic.bd
            # the same targets under both: a paired interval of the ratio
            ratio = interval.ratio_interval(automatic.bd_per_target, button.bd_per_target)
            ratios.append(ratio)
            lines.append(f'| {name} | {method} | {b.n} | {b} | {a} | {ratio} | '
                         f'{auto.first_neutral:.2f} s | {int((~auto.retargeted).sum())} |')
            data['rows'].append({
                'take': name, 'method': method, 'measured': True, 'frames': b.n,
                'bd_button': b.mean, 'bd_button_ci': b.ci, 'bd_auto': a.mean, 'bd_auto_ci': a.ci,
                'ratio': ratio.ratio, 'ratio_interval': ratio.to_json(),
                'first_neutral_s': auto.first_neutral, 'updates': auto.updates,
                'not_retargeted': int((~auto.retargeted).sum()), 'ci_method': b.method})
    worst_ratio = max(ratios, key=lambda r: r.ratio) if ratios else None
    met = worst_ratio is not None and worst_ratio.ratio <= GOAL_RATIO and not unmeasured
    worst = (f'worst ratio {worst_ratio}: {worst_ratio.verdict(GOAL_RATIO)}' if worst_ratio
             else 'nothing measured')
    missing = f'; not measurable: {", ".join(unmeasured)}' if unmeasured else ''
    data['met'] = met
    text = (
        'Each take streamed frame by frame through `NeutralTracker` (the calibration node\'s '
        '`auto_neutral`, no neutral given) against the paper\'s button (neutral of the first '
        'second). Both are scored on the same targets, the frames minus the button neutral; '
        'frames before the tracker\'s first neutral hold the rest pose. Intervals: block '
        f'bootstrap over time ({block_seconds:g} s blocks); the ratio\'s is paired (both '
        'calibrations resampled on the same blocks of frames), its 2.5 and 97.5 percentiles.'
        '\n\n' + '\n'.join(lines)
        + f'\n\nGoal (auto BD within {(GOAL_RATIO - 1) * 100:.0f}% of button on every take): '
        f'**{"met" if met else "NOT met"}** ({worst}{missing}).')
    return text, data
