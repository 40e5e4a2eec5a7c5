"""Evaluation reports: Markdown tables and matplotlib PNGs (Agg backend, no display needed)."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from face_retarget.evaluation.closed_loop import EvaluationResult
from face_retarget.evaluation.methods import BASELINES
from face_retarget.face import arkit

METHOD_TITLES = {
    'random': 'Random',
    'nearest_neighbour': 'Nearest neighbour',
    'linear_regression': 'Linear regression',
    'inverse_nn': 'NN for blendshape to command',
    'surrogate_adam_paper': "The paper's recipe (rest, 200 steps, clip at end)",
    'surrogate_adam': 'Ours (surrogate + Adam)',
    'amortized': 'Amortized (one network pass)',
    'amortized_refine': 'Amortized + 10 Adam steps',
    'oracle': 'Oracle (ground-truth commands)',
}


def _title(name: str) -> str:
    return METHOD_TITLES.get(name, name)


def methods_table(result: EvaluationResult) -> str:
    """Markdown table in the paper's layout: method, BD, wBD (mean ± 95% CI), time."""
    best_bd, best_wbd = result.best('bd'), result.best('wbd')
    lines = ['| Method | BD ↓ (± 95% CI) | wBD ↓ (± 95% CI) | ms / target |',
             '| --- | --- | --- | --- |']
    for name, r in result.methods.items():
        bd, wbd = str(r.bd), str(r.wbd)
        if name == best_bd:
            bd = f'**{bd}**'
        if name == best_wbd:
            wbd = f'**{wbd}**'
        ms = '' if name == 'oracle' else f'{r.ms_per_target:.3f}'
        lines.append(f'| {_title(name)} | {bd} | {wbd} | {ms} |')
    lines += [f'\n{_title(name)}: {note}.' for name, note in result.notes.items()]
    return '\n'.join(lines)


def solver_table(rows: Sequence[Mapping[str, Any]], chosen: Mapping[str, Any] | None = None) -> str:
    """Markdown table of the solver comparison (start x projection x skin phase), the chosen row marked."""
    lines = ['| start | projection | skin refine | BD ↓ | wBD ↓ | surrogate distance | ms / target |',
             '| --- | --- | --- | --- | --- | --- | --- |']
    for row in rows:
        mark = ' (default)' if chosen and all(
            row[k] == chosen.get(k, 0.0 if k == 'skin_refine' else None)
            for k in ('init', 'projection', 'skin_refine')) else ''
        lines.append(
            f"| {row['init']}{mark} | {row['projection']} | {row['skin_refine']:g} "
            f"| {row['bd']:.3f} ± {row['bd_ci']:.3f} "
            f"| {row['wbd']:.3f} ± {row['wbd_ci']:.3f} | {row['surrogate_distance']:.4f} "
            f"| {row['ms_per_target']:.3f} |")
    return '\n'.join(lines)


def steps_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table of error and time against optimisation steps."""
    lines = ['| steps | BD ↓ | wBD ↓ | ms / target |', '| --- | --- | --- | --- |']
    for row in rows:
        lines.append(f"| {row['steps']} | {row['bd']:.3f} ± {row['bd_ci']:.3f} "
                     f"| {row['wbd']:.3f} ± {row['wbd_ci']:.3f} | {row['ms_per_target']:.3f} |")
    return '\n'.join(lines)


def acceptance_markdown(results: list[EvaluationResult], method: str = 'surrogate_adam') -> str:
    """The issue's done-when checks, computed from the results (not written by hand)."""
    lines = []
    for result in results:
        if method not in result.methods:
            continue
        ours = result.methods[method]
        others = {n: r for n, r in result.methods.items() if n in BASELINES}
        if not others:
            continue
        parts = []
        for metric in ('bd', 'wbd'):
            best = min(others, key=lambda n: getattr(others[n], metric).mean)
            b, o = getattr(others[best], metric), getattr(ours, metric)
            lowest = o.mean < b.mean
            clear = o.mean + o.ci < b.mean - b.ci
            parts.append(f'{metric.upper()} {o.mean:.3f} vs best baseline {best} {b.mean:.3f}: '
                         f'{"lowest" if lowest else "NOT lowest"}, CIs '
                         f'{"clear" if clear else "overlap"}')
        if 'surrogate_adam_paper' in result.methods:
            paper = result.methods['surrogate_adam_paper'].bd.mean
            parts.append(f'the paper\'s recipe BD {paper:.3f}: the shipped solver\'s changes buy '
                         f'{(1 - ours.bd.mean / paper) * 100:+.1f}%')
        if 'oracle' in result.methods:
            ratio = ours.bd.mean / result.methods['oracle'].bd.mean
            parts.append(f'BD / oracle BD = {ratio:.2f} ({"within" if ratio <= 1.6 else "above"} 1.6)')
        lines.append(f'- {result.label}: ' + '; '.join(parts))
    return '\n'.join(lines) or 'no results'


def lr_table(rows: Sequence[Mapping[str, Any]], default: float | None = None) -> str:
    """Markdown table of the learning-rate sweep, the model's rate and the lowest BD marked."""
    best = min(rows, key=lambda row: row['bd'])['lr'] if rows else None
    lines = ['| learning rate | BD ↓ | wBD ↓ | surrogate distance | ms / target |',
             '| --- | --- | --- | --- | --- |']
    for row in rows:
        marks = [m for m, on in (('default', row['lr'] == default), ('lowest BD', row['lr'] == best))
                 if on]
        mark = f' ({", ".join(marks)})' if marks else ''
        lines.append(f"| {row['lr']:g}{mark} | {row['bd']:.3f} ± {row['bd_ci']:.3f} "
                     f"| {row['wbd']:.3f} ± {row['wbd_ci']:.3f} | {row['surrogate_distance']:.4f} "
                     f"| {row['ms_per_target']:.3f} |")
    return '\n'.join(lines)


def lr_verdict(rows: Sequence[Mapping[str, Any]], default: float | None,
               choice: Mapping[str, Any] | None = None) -> str:
    """Whether the model's rate is as good as the sweep's best, within the best's 95% CI;
    `choice` is the model's metadata['training']['solver_lr_choice'] when `train` chose it."""
    best = min(rows, key=lambda row: row['bd'])
    mine = next((row for row in rows if row['lr'] == default), None)
    how = ''
    if choice is not None:
        tried = ', '.join(f"{row['lr']:g}: {row['surrogate_distance']:.4f}"
                          for row in choice['rows'])
        how = (f"The model's rate {default:g} was chosen by `train`: of the candidates, the "
               f"lowest mean surrogate distance d of the commands it would send, on "
               f"{choice['tuning_targets']} validation targets ({tried}). On the face: ")
    if mine is None:
        return _joined(how, f"lowest BD at lr {best['lr']:g}; the model's rate {default} was "
                            'not swept.')
    gap = mine['bd'] - best['bd']
    text = (f"lowest BD at lr {best['lr']:g}; the model's rate {default:g} is {gap:.3f} above "
            'it, ')
    if gap <= best['bd_ci']:
        text += (f'within its 95% CI (± {best["bd_ci"]:.3f}): '
                 + ('the face confirms the choice.' if choice is not None else
                    'the sweep does not tell them apart, so the default stands.'))
    elif choice is not None:
        text += (f'outside its 95% CI (± {best["bd_ci"]:.3f}): on this face d chose a rate the '
                 f'face does not bear out (`train --solver-lr {best["lr"]:g}` records the '
                 "face's best).")
    else:
        text += (f'outside its 95% CI (± {best["bd_ci"]:.3f}): train with --solver-lr '
                 f'{best["lr"]:g}, or with the default --solver-lr auto, which chooses on the '
                 'validation split.')
    return _joined(how, text)


def _joined(lead: str, text: str) -> str:
    """`text` after `lead`, or alone as a sentence."""
    return lead + text if lead else text[0].upper() + text[1:]


def _use_agg() -> None:
    """matplotlib on the file-only Agg backend, imported only when a plot is made."""
    import matplotlib

    matplotlib.use('Agg')


def plot_methods(results: Sequence[EvaluationResult], path: str | Path) -> Path:
    """Per-method bars of BD and wBD with 95% CI, one group per evaluation."""
    _use_agg()
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = list(dict.fromkeys(n for r in results for n in r.methods))
    width = 0.8 / max(1, len(results))
    for ax, metric in zip(axes, ('bd', 'wbd')):
        for k, result in enumerate(results):
            xs = [i + k * width for i, n in enumerate(names) if n in result.methods]
            vals = [getattr(result.methods[n], metric) for n in names if n in result.methods]
            ax.bar(xs, [v.mean for v in vals], width, yerr=[v.ci for v in vals], capsize=3,
                   label=f'{result.label}\n({result.interval_note()})')
        ax.set_xticks([i + width * (len(results) - 1) / 2 for i in range(len(names))])
        ax.set_xticklabels(names, rotation=30, ha='right', fontsize=8)
        ax.set_ylabel(f'{metric.upper()} (mean, 95% CI)')
        ax.grid(axis='y', alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_per_blendshape(result: EvaluationResult, path: str | Path,
                        methods: Sequence[str] | None = None) -> Path:
    """Mean absolute error per blendshape for some methods (52 bars each)."""
    _use_agg()
    import matplotlib.pyplot as plt

    methods = [m for m in (methods or result.methods) if m in result.methods]
    fig, ax = plt.subplots(figsize=(14, 4))
    x = np.arange(arkit.NUM_BLENDSHAPES)
    width = 0.8 / max(1, len(methods))
    for k, name in enumerate(methods):
        ax.bar(x + k * width, result.methods[name].per_blendshape, width, label=name)
    ax.set_xticks(x + width * (len(methods) - 1) / 2)
    ax.set_xticklabels(arkit.ARKIT_NAMES, rotation=90, fontsize=7)
    ax.set_ylabel('mean |error|')
    ax.set_title(f'Per-blendshape error: {result.label} (mean over {result.n_targets} targets)')
    ax.legend(fontsize=8)
    ax.grid(axis='y', alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_steps(rows: Sequence[Mapping[str, Any]], path: str | Path, note: str = '') -> Path:
    """The paper's Fig. 4: error against optimisation steps, time per target annotated;
    `note` (the targets, their count and interval method) is the title."""
    _use_agg()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    steps = [r['steps'] for r in rows]
    for metric in ('bd', 'wbd'):
        ax.errorbar(steps, [r[metric] for r in rows], yerr=[r[f'{metric}_ci'] for r in rows],
                    marker='o', capsize=3, label=metric.upper())
    for r in rows:
        ax.annotate(f"{r['ms_per_target']:.2f} ms", (r['steps'], r['wbd']),
                    textcoords='offset points', xytext=(0, 8), ha='center', fontsize=7)
    ax.set_xlabel('optimisation steps')
    ax.set_ylabel('closed-loop error (mean, 95% CI)')
    ax.set_xscale('symlog', linthresh=10)
    if note:
        ax.set_title(note, fontsize=8)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def linked_reports(folder: Path, report_dir: Path, regenerate: str) -> str:
    """Links to the generated reports in `folder` (the unseen faces), with the robot, date and
    commit each records, so a reader sees what they are and how old; '' without any."""
    import os

    reports = sorted(folder.glob('*.md')) if folder.is_dir() else []
    if not reports:
        return ''
    lines = [f'Regenerated with `{regenerate}`; each is a full demo on another face.', '']
    for path in reports:
        fields = dict(re.findall(r'^- \*\*(\w[\w ]*)\*\*: (.*)$', path.read_text(), flags=re.M))
        link = os.path.relpath(path.resolve(), report_dir.resolve())
        lines.append(f'- [{path.stem}]({link}): {fields.get("robot", "")} '
                     f'(generated {fields.get("date", "?")}, commit {fields.get("commit", "?")})')
    return '\n'.join(lines)


def write_markdown(path: str | Path, title: str, provenance: Mapping[str, Any],
                   sections: Sequence[tuple[str, str]]) -> Path:
    """A generated report: title, a 'do not edit' note, provenance, then (heading, body)s."""
    lines = [f'# {title}', '',
             '_Generated by `face-retarget`; do not edit by hand: rerun the command below._', '']
    for key, value in provenance.items():
        lines.append(f'- **{key}**: {value}')
    lines.append('')
    for heading, body in sections:
        lines += [f'## {heading}', '', body.rstrip(), '']
    path = Path(path)
    path.write_text('\n'.join(lines))
    return path
