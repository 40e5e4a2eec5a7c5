"""The learning curves in EVALUATION.md: a table, the goals checked, and one plot."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from face_retarget.evaluation.metrics import IntervalError, RatioCI
from face_retarget.sampling.curves import FIRST_ROUND_OF_RANDOM, CurvePoint, CurveResult

GOALS = ((5000, 1.0, 1.05), (2000, 1.15, 1.15))   # (samples, human BD ratio, robot BD ratio)


def _reference(result: CurveResult) -> CurvePoint | None:
    """The random model of the largest size: what the goals compare with."""
    randoms = [p for p in result.points if p.strategy == 'random']
    return max(randoms, key=lambda p: p.samples) if randoms else None


def _ratio(result: CurveResult, point: CurvePoint, ref: CurvePoint, which: str
           ) -> tuple[float, RatioCI | None]:
    """point's BD over the reference's on `which` targets, and its paired interval where both
    points keep their BD per target (None otherwise)."""
    ratio = getattr(point, which)['bd'].mean / getattr(ref, which)['bd'].mean
    rule = result.rules.get(which)
    if rule is None or which not in point.bd_per_target or which not in ref.bd_per_target:
        return ratio, None
    try:
        return ratio, rule.ratio_interval(point.bd_per_target[which], ref.bd_per_target[which])
    except IntervalError:
        return ratio, None


def _ratio_text(ratio: float, interval: RatioCI | None, goal: float) -> str:
    if interval is None:
        return f'{ratio:.3f} x'
    return f'{ratio:.3f} x [{interval.low:.3f}, {interval.high:.3f}; {interval.verdict(goal)}]'


def goal_lines(result: CurveResult) -> tuple[list[str], list[dict[str, Any]]]:
    """The issue's goals for every strategy, computed from the points (on the mean over the
    training seeds where a point holds several; verdicts on the ratio of means, paired
    intervals beside them)."""
    ref = _reference(result)
    if ref is None:
        return ['No random curve: the goals compare with it.'], []
    lines, rows = [], []
    for samples, human_goal, robot_goal in GOALS:
        for strategy in result.spec.strategies:
            point = result.point(strategy, samples)
            if point is None or point is ref:
                continue
            h, h_ci = _ratio(result, point, ref, 'human')
            r, r_ci = _ratio(result, point, ref, 'robot')
            met = h <= human_goal and r <= robot_goal
            rows.append({'strategy': strategy, 'samples': samples, 'human_ratio': h,
                         'robot_ratio': r, 'met': met,
                         'human_ratio_interval': h_ci.to_json() if h_ci else None,
                         'robot_ratio_interval': r_ci.to_json() if r_ci else None})
            lines.append(
                f'- {strategy}, {samples} samples: human BD {point.human["bd"].mean:.3f} = '
                f'{_ratio_text(h, h_ci, human_goal)} random-{ref.samples}\'s (goal <= '
                f'{human_goal:g}), robot BD {point.robot["bd"].mean:.3f} = '
                f'{_ratio_text(r, r_ci, robot_goal)} (goal <= {robot_goal:g}): '
                f'**{"met" if met else "NOT met"}**')
    smallest = min(result.spec.sizes)
    if result.baselines:
        for strategy in result.spec.strategies:
            point = result.point(strategy, smallest)
            if point is None:
                continue
            beaten = []
            for evaluation, scores in zip(result.baselines, (point.robot, point.human)):
                others = {n: r.bd.mean for n, r in evaluation.methods.items()
                          if n != 'surrogate_adam'}
                best = min(others, key=others.__getitem__)
                beaten.append(f'{evaluation.label}: {scores["bd"].mean:.3f} vs best baseline '
                              f'{best} {others[best]:.3f} '
                              f'({"beats" if scores["bd"].mean < others[best] else "does NOT beat"})')
            lines.append(f'- Beyond: {strategy}, {smallest} samples against every baseline '
                         f'trained on random-{ref.samples}: ' + '; '.join(beaten))
    return lines, rows


def curves_table(result: CurveResult) -> str:
    """One row per point: size, robot time, training, BD and wBD on both target sets; with
    several training seeds, each seed's model's BD too."""
    seeded = any(len(p.seeds) > 1 for p in result.points)
    extra = ' robot BD per seed | human BD per seed |' if seeded else ''
    lines = ['| strategy | samples | robot h | rounds\' training s | model training s | surrogate '
             f'| robot BD ↓ | robot wBD ↓ | {result.human_label} BD ↓ | {result.human_label} wBD ↓ |'
             + extra,
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |'
             + (' --- | --- |' if seeded else '')]
    for p in sorted(result.points, key=lambda p: (p.strategy, p.samples)):
        hours = f'{p.robot_hours:.2f}' + ('' if p.robot_time_measured else '*')
        each = ''.join(f' {", ".join(f"{v:.3f}" for v in p.seed_bd.get(w, ()))} |'
                       for w in ('robot', 'human')) if seeded else ''
        lines.append(f'| {p.strategy} | {p.samples} | {hours} | {p.rounds_train_seconds:.0f} '
                     f'| {p.model_train_seconds:.0f} | {p.surrogate} | {p.robot["bd"]} | {p.robot["wbd"]} '
                     f'| {p.human["bd"]} | {p.human["wbd"]} |' + each)
    return '\n'.join(lines)


def plot_curves(result: CurveResult, path: Path) -> Path:
    """BD and wBD against samples, 95% intervals, robot targets and the human take side by
    side, robot hours on the top axis."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    colours = {'random': 'tab:blue', 'active': 'tab:orange'}
    for ax, which, title in ((axes[0], 'robot', 'robot targets'),
                             (axes[1], 'human', f'human take {result.human_label} (held out)')):
        for strategy in result.spec.strategies:
            pts = sorted((p for p in result.points if p.strategy == strategy),
                         key=lambda p: p.samples)
            xs = [p.samples for p in pts]
            for metric, style in (('bd', '-o'), ('wbd', '--s')):
                vals = [getattr(p, which)[metric] for p in pts]
                ax.errorbar(xs, [v.mean for v in vals], yerr=[v.ci for v in vals], fmt=style,
                            capsize=3, color=colours.get(strategy), markersize=4,
                            label=f'{strategy} {metric.upper()}')
        ax.set_xscale('log')
        ax.set_xlabel('training samples')
        ax.set_ylabel('BD / wBD (mean, 95% interval)')
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ref = next((p for p in result.points), None)
        if ref is not None and ref.samples:
            per_sample = ref.robot_hours / ref.samples
            top = ax.secondary_xaxis('top', functions=(lambda n, k=per_sample: n * k,
                                                      lambda h, k=per_sample: h / k))
            top.set_xlabel('robot hours', fontsize=8)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _seeds_sentence(result: CurveResult) -> str:
    seeds = result.spec.seeds()
    if len(seeds) == 1:
        return (f'One model per point (training seed {seeds[0]}). Models trained on the same '
                'samples from other seeds differ, so a verdict here rests on one draw; '
                '`demo --curve-seeds K` averages K of them.')
    return (f'{len(seeds)} models per point, each with its own training seed ('
            f'{", ".join(map(str, seeds))}: its split of the n samples into training and '
            'validation, and its initial weights), all scored on the same targets. A point\'s '
            'BD is their mean target by target, with the interval of that mean; each model\'s '
            'own BD is in the last columns, its training time the mean per model. The goals '
            'compare these means; their intervals are paired bootstraps of the ratio over '
            'the same targets (a take\'s in blocks over time), which cover the targets, not '
            'the training: the per-seed columns show that.')


def _split_sentence(ratios: Sequence[float]) -> str:
    train, val, test = (float(r) for r in ratios)
    total = train + val + test
    share = ', '.join(f'{100 * r / total:g}% to {what}' for r, what in
                      ((train, 'train on'), (val, 'validate on'), (test, 'test on')) if r)
    return (f'Split: each model\'s n samples, {share} (split seed = training seed)'
            + ('; no test split: every model is scored on the targets\' collection, so none of '
               'its own samples is left unused.' if not test else '.'))


def curves_markdown(result: CurveResult, plot: Path | None, report_dir: Path) -> str:
    """The EVALUATION.md section."""
    import os

    spec = result.spec
    a = spec.active
    measured = any(p.robot_time_measured for p in result.points)
    lines = [
        f'Sizes {", ".join(map(str, sorted(spec.sizes)))}; strategies '
        f'{", ".join(spec.strategies)}; readings {result.settle!r}. Each model is trained on '
        'the first n samples of its strategy\'s collection (what a collection of n samples '
        'makes), all with the same training, and scored with surrogate_adam on the same '
        f'settled targets: {result.targets_label} (no model trained on it; `evaluate --targets`), '
        f'and the human take {result.human_label}, held out from everything (block-bootstrap '
        'interval over time). The active prior is alex_rom_3.csv only; alex_rom_4.csv and the '
        'Live Link packets are never learnt from.',
        '',
        _seeds_sentence(result),
        '',
        'Training: ' + ', '.join(c.label() for c in spec.configs) + (
            f'; a model of n < {spec.distil_to} samples also learns from {spec.distil_to} - n '
            'skin-safe random commands labelled by the mean of '
            f'{spec.teachers} additive teacher{"s" if spec.teachers > 1 else ""} (MLP + '
            'per-actuator Gaussian bumps) trained on the same n samples from different '
            'initial weights (`method.distillation`, `train --distil --teachers`). That '
            'surrogate is kept only where its validation loss on the real samples is below '
            'the one trained on them alone (column surrogate: distilled, '
            f'or plain kept). Then up to {spec.distil_rounds} born-again round(s): the kept '
            'surrogate relabels the same commands for a fresh one, kept while that validation '
            'loss falls (`train --distil-rounds`; the column counts the rounds kept). '
            f'{spec.distil_to} samples and more: the paper\'s training.'
            if spec.distil_to else
            "; the paper's training (no distillation: `demo --curve-distil-to 0`)."),
        '',
        _split_sentence(spec.split_ratios),
        '',
        f'Active: first round {a.first_round} random, then rounds of {a.round_size}: '
        f'{a.random_share:g} random, {a.prior_share:g} solved for the prior\'s faces, '
        f'{round(max(0.0, 1 - a.random_share - a.prior_share), 6):g} near the worst-predicted validation '
        f'samples, noise {a.noise:g} (normalised); each '
        f'round trains {a.epochs} epochs warm-started on {a.threads} thread(s). '
        + (f'Its first {a.first_round} samples are random\'s own, readings included, so its '
           f'points up to {a.first_round} are random\'s models and scores (column surrogate), '
           'not trained again. ' if any(p.surrogate == FIRST_ROUND_OF_RANDOM
                                        for p in result.points) else '')
        + 'Robot hours: '
        + ('the bag\'s measured robot_seconds.' if measured else
           'no robot time measured with these readings, so 1 s + the settle time per sample '
           '(marked *).') + ' Rounds\' training is extra time between rounds (the robot waits).',
        '',
        curves_table(result),
        '',
        'Goals (issue 12), against the largest random model:',
        '',
        *goal_lines(result)[0],
    ]
    if result.baselines:
        lines += ['', 'Baselines trained on the largest random collection:', '',
                  '| targets | ' + ' | '.join(result.baselines[0].methods) + ' |',
                  '| --- |' + ' --- |' * len(result.baselines[0].methods)]
        for evaluation in result.baselines:
            lines.append(f'| {evaluation.label} | '
                         + ' | '.join(str(r.bd) for r in evaluation.methods.values()) + ' |')
    if plot is not None:
        lines += ['', f'![learning curves]({os.path.relpath(plot.resolve(), report_dir)})']
    lines += ['', 'Wall time: ' + ', '.join(f'{k} {v:.0f} s' for k, v in result.seconds.items())
              + '.']
    return '\n'.join(lines)


def curves_json(result: CurveResult) -> dict[str, Any]:
    """The study as plain data."""
    return {'points': [p.to_json() for p in result.points],
            'goals': goal_lines(result)[1], 'settle': result.settle,
            'baselines': [b.to_json() for b in result.baselines], 'seconds': result.seconds}
