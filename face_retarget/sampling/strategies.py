"""The sampling strategies by name, as `collect`, the CLI and the collector node build them."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from face_retarget.data.collection import CommandSampler, RandomSampler
from face_retarget.face.robot import RobotDescription
from face_retarget.sampling.active import ActiveSampler, ActiveSettings, check_samples
from face_retarget.sampling.prior import load_prior

STRATEGIES = ('random', 'active')


def make_sampler(
    name: str,
    robot: RobotDescription,
    seed: int,
    samples: int,
    *,
    priors: Sequence[str | Path] = (),
    settings: ActiveSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> CommandSampler:
    """The sampler of strategy `name`; ValueError (PriorError) for settings it cannot use."""
    if name not in STRATEGIES:
        raise ValueError(f'unknown strategy {name!r}; choose from {", ".join(STRATEGIES)}')
    if name == 'random':
        if priors:
            raise ValueError('a prior is used only by --strategy active')
        return RandomSampler(robot, seed)
    settings = settings or ActiveSettings()
    settings.check()
    check_samples(settings, samples)
    prior = load_prior(priors) if priors else None
    return ActiveSampler(robot, seed, settings, prior, progress=progress)
