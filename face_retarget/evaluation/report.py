"""Evaluation reports: Markdown tables and matplotlib PNGs (Agg backend, no display needed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from face_retarget.evaluation.closed_loop import EvaluationResult
from face_retarget.face import arkit

METHOD_TITLES = {
    'random': 'Random',
    'nearest_neighbour': 'Nearest neighbour',
    'linear_regression': 'Linear regression',
    'inverse_nn': 'NN for blendshape to command',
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
    lines = ['| Method | BD ↓ | wBD ↓ | ms / target |', '| --- | --- | --- | --- |']
    for name, r in result.methods.items():
        bd, wbd = str(r.bd), str(r.wbd)
        if name == best_bd:
            bd = f'**{bd}**'
        if name == best_wbd:
            wbd = f'**{wbd}**'
        ms = '' if name == 'oracle' else f'{r.ms_per_target:.3f}'
        lines.append(f'| {_title(name)} | {bd} | {wbd} | {ms} |')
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
                   label=result.label)
        ax.set_xticks([i + width * (len(results) - 1) / 2 for i in range(len(names))])
        ax.set_xticklabels(names, rotation=30, ha='right', fontsize=8)
        ax.set_ylabel(f'{metric.upper()} (mean, 95% CI)')
        ax.grid(axis='y', alpha=0.3)
    axes[0].legend(fontsize=8)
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
    ax.set_title(f'Per-blendshape error: {result.label}')
    ax.legend(fontsize=8)
    ax.grid(axis='y', alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_steps(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """The paper's Fig. 4: error against optimisation steps, time per target annotated."""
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
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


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
