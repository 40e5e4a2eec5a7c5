"""A SurrogateMLP's parameters as float32 numpy arrays: what the fast kernels compute with.

Both kernels (`solver.torch_kernel`, `solver.numba_kernel`) read these arrays, never the module:
a module here and the kernels below it keep `solver.fast` free of import cycles.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from face_retarget.method.model import SurrogateMLP

_F32 = np.float32


@dataclass(frozen=True)
class SurrogateWeights:
    """A SurrogateMLP's parameters as contiguous float32 numpy arrays (torch layout: out x in)."""

    w_in: NDArray[np.float32]        # (H, C)
    b_in: NDArray[np.float32]        # (H,)
    w_hidden: NDArray[np.float32]    # (D, H, H)
    b_hidden: NDArray[np.float32]    # (D, H)
    w_out: NDArray[np.float32]       # (B, H)
    b_out: NDArray[np.float32]       # (B,)
    activation: str

    @classmethod
    def from_module(cls, surrogate: SurrogateMLP) -> SurrogateWeights:
        """Copy the parameters of `surrogate` (detached, on the CPU)."""
        def arr(t: torch.Tensor) -> NDArray[np.float32]:
            return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=_F32)

        hidden = surrogate.hidden_layers
        width = surrogate.input.out_features
        return cls(
            w_in=arr(surrogate.input.weight),
            b_in=arr(surrogate.input.bias),
            w_hidden=(np.stack([arr(layer.weight) for layer in hidden]) if hidden
                      else np.zeros((0, width, width), _F32)),
            b_hidden=(np.stack([arr(layer.bias) for layer in hidden]) if hidden
                      else np.zeros((0, width), _F32)),
            w_out=arr(surrogate.output.weight),
            b_out=arr(surrogate.output.bias),
            activation=surrogate.config['activation'],
        )

    def masked(self, keep: NDArray[np.intp]) -> SurrogateWeights:
        """Only the output rows in `keep` (indices): the others carry zero loss weight."""
        return SurrogateWeights(
            self.w_in, self.b_in, self.w_hidden, self.b_hidden,
            np.ascontiguousarray(self.w_out[keep]), np.ascontiguousarray(self.b_out[keep]),
            self.activation,
        )


# Converted weights per module; refreshed when any parameter changes (torch bumps _version
# on every in-place update, e.g. an optimiser step) so a retrained surrogate is never stale.
_CacheEntry = tuple[list[torch.nn.Parameter], tuple[int, ...], SurrogateWeights]
_WEIGHT_CACHE: weakref.WeakKeyDictionary[SurrogateMLP, _CacheEntry] = weakref.WeakKeyDictionary()


def surrogate_weights(surrogate: torch.nn.Module) -> SurrogateWeights:
    """Cached float32 numpy copy of a SurrogateMLP's parameters (TypeError for other modules)."""
    if not isinstance(surrogate, SurrogateMLP):
        raise TypeError(f'the fast solver needs a SurrogateMLP, got {type(surrogate).__name__}')
    cached = _WEIGHT_CACHE.get(surrogate)
    if cached is not None:
        params, stamp, weights = cached
        if tuple(p._version for p in params) == stamp:   # per-frame path: no module walk
            return weights
    params = list(surrogate.parameters())
    weights = SurrogateWeights.from_module(surrogate)
    _WEIGHT_CACHE[surrogate] = (params, tuple(p._version for p in params), weights)
    return weights
