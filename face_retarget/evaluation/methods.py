"""Evaluation methods: the registry of callables ``targets (N, 52) calibrated -> commands (N, C)``.

Methods are built from an EvaluationContext by factories kept in a registry, so adding one is
one call::

    register_method('amortized', lambda ctx: AmortizedSolver(ctx.bundle).solve)

`oracle` is reserved: it re-applies a robot test set's own ground-truth commands.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from face_retarget.face.robot import RobotDescription
from face_retarget.method.amortized import AMORTIZED_METHODS
from face_retarget.method.baselines import (
    InverseNetworkBaseline,
    LinearRegressionBaseline,
    NearestNeighbourBaseline,
    RandomBaseline,
    inverse_network_from_state,
)
from face_retarget.method.model import ModelBundle
from face_retarget.method.solver.paper import paper_retargeter
from face_retarget.method.solver.retargeter import Retargeter

Method = Callable[[np.ndarray], np.ndarray]


@dataclass
class EvaluationContext:
    """What method factories may use: the model, its training set, a seed."""

    retargeter: Retargeter
    train_commands: np.ndarray      # (M, C) actuator units
    train_targets: np.ndarray       # (M, 52) calibrated
    seed: int = 0

    @property
    def bundle(self) -> ModelBundle:
        """The model file the retargeter solves with."""
        return self.retargeter.bundle

    @property
    def robot(self) -> RobotDescription:
        """The model's robot description."""
        return self.retargeter.robot


MethodFactory = Callable[[EvaluationContext], Method]
METHODS: dict[str, MethodFactory] = {}


def register_method(name: str, factory: MethodFactory, *, replace: bool = False) -> None:
    """Add a method to the registry: `factory(context)` returns the method's callable."""
    if name in METHODS and not replace:
        raise ValueError(f'method {name!r} is already registered')
    if name == 'oracle':
        raise ValueError("'oracle' is reserved: it re-applies the test set's own commands")
    METHODS[name] = factory


def _inverse_nn(ctx: EvaluationContext) -> Method:
    info = ctx.bundle.metadata.get('inverse_nn')
    state = ctx.bundle.extra_state.get('inverse_nn')
    if not info or not state:
        raise ValueError('the model file has no inverse network (train it with `train`)')
    return InverseNetworkBaseline(ctx.robot, inverse_network_from_state(info['architecture'], state))


register_method('random', lambda ctx: RandomBaseline(ctx.robot, seed=ctx.seed))
register_method('nearest_neighbour', lambda ctx: NearestNeighbourBaseline(
    ctx.robot, ctx.train_commands, ctx.train_targets))
register_method('linear_regression', lambda ctx: LinearRegressionBaseline(
    ctx.robot, ctx.train_commands, ctx.train_targets))
register_method('inverse_nn', _inverse_nn)
class PaperRecipe:
    """surrogate_adam_paper: the paper's recipe (rest start, 200 steps, clip at the end, no skin
    phase, lr chosen by the surrogate distance d); `description` says which lr and why."""

    def __init__(self, ctx: EvaluationContext) -> None:
        tuning = paper_retargeter(ctx.retargeter, ctx.train_targets)
        self.retargeter = tuning.retargeter
        self.description = tuning.describe()

    def __call__(self, targets: np.ndarray) -> np.ndarray:
        """Integer commands of the paper's recipe."""
        return self.retargeter.solve(targets)


register_method('surrogate_adam', lambda ctx: ctx.retargeter.solve)
register_method('surrogate_adam_paper', PaperRecipe)
DEFAULT_METHODS = ('random', 'nearest_neighbour', 'linear_regression', 'inverse_nn',
                   'surrogate_adam_paper', 'surrogate_adam')
BASELINES = ('random', 'nearest_neighbour', 'linear_regression', 'inverse_nn')


def _amortized(name: str) -> MethodFactory:
    def factory(ctx: EvaluationContext) -> Method:
        from face_retarget.method.amortized import amortized_methods, has_amortized

        if not has_amortized(ctx.bundle):
            raise ValueError(f'{name}: the model file has no amortized network '
                             '(add one with face-retarget train-amortized)')
        return amortized_methods(ctx.bundle)[name]
    return factory


for _name in AMORTIZED_METHODS:
    register_method(_name, _amortized(_name))


def default_methods(bundle: ModelBundle) -> tuple[str, ...]:
    """The paper's methods, plus the amortized ones when the model file carries the network."""
    from face_retarget.method.amortized import has_amortized

    return DEFAULT_METHODS + (AMORTIZED_METHODS if has_amortized(bundle) else ())


def build_methods(context: EvaluationContext, names: Iterable[str] | None = None) -> dict[str, Method]:
    """Callables for the named methods (default: the paper's baselines and surrogate_adam)."""
    names = list(DEFAULT_METHODS if names is None else names)
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise ValueError(f'unknown method(s) {unknown}; registered: {sorted(METHODS)}')
    return {name: METHODS[name](context) for name in names}
