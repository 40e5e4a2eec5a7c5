"""Table I on the 'hard' virtual face (`face.hard`), and the paper side by side.

Issue 13, part 3: does the inverse network fail there as the paper reports, and does the
method still win?

The hard face is collected with settled readings (its own `observe`, the paper's wait after
each command), trained with the same grids as the default face, and scored on its held-out
test split like Table I.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from face_retarget.data.collection import collect
from face_retarget.data.dataset import load_collections
from face_retarget.evaluation.closed_loop import EvaluationResult, evaluate_methods, model_split
from face_retarget.evaluation.methods import DEFAULT_METHODS, build_methods
from face_retarget.evaluation.paper_tables import ratio_table
from face_retarget.face.hard import hard_face, make_hard_face
from face_retarget.face.robot import RobotDescription
from face_retarget.face.sim import load_sim_parameters, random_sim_parameters, sim_parameters_path
from face_retarget.method.model import save_model
from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.training import TrainConfig, fit_model

HARD_FACE = 'sim-hard'


def hard_face_table_one(
    robot: RobotDescription, out: Path, samples: int, configs: Sequence[TrainConfig],
    inverse_configs: Sequence[TrainConfig], *, seed: int = 0, split_seed: int = 0,
    face_seed: int = 0, test_limit: int = 0, workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> tuple[EvaluationResult, str, float]:
    """(Table I on the hard face, the preset's description, wall seconds).

    `seed` draws the commands; `face_seed` makes the face (a robot without a `_sim.yaml` gets
    a random face of that seed, as `--face sim` does) and its camera noise."""
    say = progress or (lambda message: None)
    start = time.perf_counter()
    bag, model = out / 'collection_hard', out / 'model_hard.pt'
    say(f'hard face: collecting {samples} settled samples')
    collect(make_hard_face(robot, seed=face_seed), robot, bag, samples, seed=seed,
            resume=bag.exists(), face_spec=HARD_FACE, settle='observe')
    data = load_collections([bag])
    say('hard face: training')
    bundle = fit_model(data, configs, inverse_configs, seed=split_seed, workers=workers)
    save_model(model, bundle)
    retargeter = Retargeter(bundle)
    split = model_split(retargeter, data, seed=seed)
    n = test_limit if 0 < test_limit < split.test_targets.shape[0] else split.test_targets.shape[0]
    say('hard face: evaluating')
    result = evaluate_methods(
        build_methods(split.context, DEFAULT_METHODS), split.test_targets[:n],
        make_hard_face(robot, seed=face_seed), robot, split.robot_default, split.weights,
        oracle_commands=split.test_commands[:n],
        label=f'Robot face ({HARD_FACE}): held-out test split of {bag.name}')
    path = sim_parameters_path(robot)
    base = load_sim_parameters(path, robot) if path else random_sim_parameters(robot, seed=face_seed)
    return result, hard_face(robot, base).describe(), time.perf_counter() - start


def _verdict(result: EvaluationResult) -> str:
    bd = {m: r.bd for m, r in result.methods.items()}
    inv, lr, ours, rnd = bd['inverse_nn'], bd['linear_regression'], bd['surrogate_adam'], bd['random']
    fails = inv.mean - inv.ci > lr.mean + lr.ci
    near_random = inv.mean >= 0.8 * rnd.mean
    others = [m for m in bd if m not in ('surrogate_adam', 'oracle')]
    best_other = min(others, key=lambda m: bd[m].mean)
    wins = ours.mean + ours.ci < bd[best_other].mean - bd[best_other].ci
    worse = ('worse, intervals clear (the paper: linear regression beats it)' if fails
             else 'NOT clearly worse than linear regression')
    return (f'Inverse network {inv} against linear regression {lr}: {worse}; '
            f'{"near" if near_random else "far from"} random ({rnd}, ratio {inv.mean / rnd.mean:.2f}; '
            f'the paper: 2.598 / 2.762 = 0.94). Ours {ours} against the best other method '
            f'{best_other} {bd[best_other]}: {"wins, intervals clear" if wins else "does NOT clearly win"}.')


def paper_comparison_section(
    paper: dict[str, Any], default_results: Sequence[EvaluationResult],
    hard: EvaluationResult | None, hard_description: str, seconds: float,
) -> tuple[str, dict[str, Any]]:
    """(Markdown, JSON): ratio table (paper, default face, human takes, hard face), then the
    hard face's Table I and what it shows."""
    here: list[tuple[str, str, EvaluationResult]] = []
    for result in default_results:
        title = ('default face, robot' if result.label.startswith('Robot')
                 else result.label.split(' on ')[0].replace('Human take ', ''))
        here.append((title, 'I' if result.label.startswith('Robot') else 'II', result))
    if hard is not None:
        here.append(('hard face, robot', 'I', hard))
    table, data = ratio_table(paper, here)
    text = [
        'Each baseline\'s BD divided by the method\'s (surrogate_adam) BD: above 1 the baseline '
        'is worse by that factor. The paper\'s columns come from its Tables I and II, read from '
        'its text; the others from the tables above.', '', table, '']
    if hard is None:
        text.append('Hard face: not run (--hard-face-samples 0).')
    else:
        from face_retarget.evaluation.report import methods_table

        text += [
            f'**The hard face** (`--face {HARD_FACE}`, face.hard): {hard_description}. Table I '
            f'there ({hard.interval_note()}; collection, training and evaluation took '
            f'{seconds:.0f} s):', '', methods_table(hard), '', _verdict(hard)]
        data['hard_face'] = hard.to_json() | {'preset': hard_description, 'verdict': _verdict(hard)}
    return '\n'.join(text), data


def paper_side_by_side(
    paper_path: Path, robot: RobotDescription, out: Path, default_results: Sequence[EvaluationResult],
    *, samples: int, configs: Sequence[TrainConfig], inverse_configs: Sequence[TrainConfig],
    seed: int = 0, split_seed: int = 0, face_seed: int = 0, test_limit: int = 0,
    workers: int = 1, progress: Callable[[str], None] | None = None,
) -> tuple[str, dict[str, Any]]:
    """The demo's section: the hard face's Table I (`samples` 0: not run) and the ratios."""
    from face_retarget.evaluation.paper_tables import paper_tables

    if not paper_path.is_file():
        return f'Not run: the paper\'s text {paper_path} is not there.', {}
    hard, note, seconds = None, '', 0.0
    if samples > 0:
        hard, note, seconds = hard_face_table_one(
            robot, out, samples, configs, inverse_configs, seed=seed, split_seed=split_seed,
            face_seed=face_seed, test_limit=test_limit, workers=workers, progress=progress)
    return paper_comparison_section(paper_tables(paper_path), default_results, hard, note, seconds)
