"""Sampling strategies that learn while they collect, and the study that compares them.

- `prior`: a human prior (Live Link Face takes, the held-out ones refused) as calibrated targets;
- `active`: the `active` strategy, rounds of train-then-choose as a `data.collection`
  CommandSampler, resumable exactly;
- `strategies`: the registry (`random`, `active`) the CLI and the collector node build from.

It stands above `evaluation` (the prior's calibration, the learning curves' scoring) and below
`nodes`. No ROS.
"""

from face_retarget.sampling.active import ActiveSampler, ActiveSettings, check_samples
from face_retarget.sampling.prior import HumanPrior, PriorError, load_prior
from face_retarget.sampling.strategies import STRATEGIES, make_sampler

__all__ = ['STRATEGIES', 'ActiveSampler', 'ActiveSettings', 'HumanPrior', 'PriorError',
           'check_samples', 'load_prior', 'make_sampler']
