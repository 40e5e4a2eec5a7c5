"""Hostile contents for the graph's Float32MultiArray topics, generated from a seed.

What a stranger on the ROS domain can publish: wrong sizes (empty, one short, one long, far
too many), NaN and inf anywhere, values far out of range (huge, negative, float32's limits),
and for command topics every actuator at its maximum and both sides of every antagonistic pair
at full, alone and together. Each message is labelled FUZZ in its layout, so the observer can
tell the nodes' own messages on the same topic from these.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from face_retarget.face.robot import RobotDescription

FUZZ = 'fuzz'   # layout label of every hostile message
FLOAT32_MAX = float(np.finfo(np.float32).max)

Hostile = tuple[str, np.ndarray]   # (kind, values)



def hostile_message(rng: np.random.Generator, size: int, robot: RobotDescription | None) -> Hostile:
    """One hostile message for a topic of `size` values (commands of `robot` when given)."""
    hi = 1.0 if robot is None else float(robot.upper.max())
    base = rng.uniform(0.0, hi, size)
    kinds: list[Callable[[], Hostile]] = [
        lambda: ('empty', np.zeros(0)),
        lambda: ('one_short', base[:-1]),
        lambda: ('one_long', np.append(base, 0.5)),
        lambda: ('wrong_size', rng.uniform(0, hi, int(rng.choice([1, 2, size // 2, 2 * size, 1000]))
                                           ).astype(np.float64)),
        lambda: ('nan', _poke(base, rng, np.nan)),
        lambda: ('inf', _poke(base, rng, np.inf)),
        lambda: ('minus_inf', _poke(base, rng, -np.inf)),
        lambda: ('huge', _poke(base, rng, float(rng.choice([1e6, 1e30, FLOAT32_MAX])))),
        lambda: ('negative', _poke(base, rng, float(rng.choice([-1.0, -1e6, -FLOAT32_MAX])))),
        lambda: ('all_huge', np.full(size, float(rng.choice([1e3, 1e9, FLOAT32_MAX])))),
    ]
    if robot is not None:
        kinds += [
            lambda: ('all_at_max', robot.upper.astype(np.float64).copy()),
            lambda: ('one_pair_both_full', _pair_full(robot, rng, every=False)),
            lambda: ('every_pair_both_full', _pair_full(robot, rng, every=True)),
            lambda: ('fractional', base + 0.5),
        ]
    return kinds[int(rng.integers(len(kinds)))]()


def _poke(base: np.ndarray, rng: np.random.Generator, value: float) -> np.ndarray:
    out = base.copy()
    where = rng.random(out.size) < rng.choice([0.05, 0.5, 1.0])
    where[int(rng.integers(out.size))] = True
    out[where] = value
    return out


def _pair_full(robot: RobotDescription, rng: np.random.Generator, every: bool) -> np.ndarray:
    out = robot.sample_commands(rng, 1)[0]
    pairs = robot.antagonistic_pairs if every else \
        [robot.antagonistic_pairs[int(rng.integers(len(robot.antagonistic_pairs)))]]
    for i, j in pairs:
        out[i], out[j] = robot.upper[i], robot.upper[j]
    return out
