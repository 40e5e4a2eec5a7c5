"""The paper side by side: its Tables I and II read from its text, and the ratios of each
baseline's BD over the method's, there and here (issue 13, part 3).

A ratio (baseline BD / our BD) is comparable across faces and scales where raw BD is not:
above 1 the baseline is worse than the method by that factor.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from face_retarget.evaluation.closed_loop import EvaluationResult

# The paper's row names -> this project's method names.
PAPER_METHODS = {
    'Random': 'random',
    'Nearest neighbor': 'nearest_neighbour',
    'Linear regression': 'linear_regression',
    'NN for blendshape to command': 'inverse_nn',
    'Ours': 'surrogate_adam',
}
OURS = 'surrogate_adam'
_ROW = re.compile(r'^(?P<name>[A-Za-z ]+?)\s+(?P<bd>[\d.]+) ± (?P<bd_ci>[\d.]+)\s+'
                  r'(?P<wbd>[\d.]+) ± (?P<wbd_ci>[\d.]+)\s*$')


class PaperTableError(ValueError):
    """The paper's text does not hold the table as expected."""


def paper_tables(path: str | Path) -> dict[str, dict[str, dict[str, float]]]:
    """{'I': {method: {'bd', 'bd_ci', 'wbd', 'wbd_ci'}}, 'II': ...} from the paper's text."""
    text = Path(path).read_text()
    tables: dict[str, dict[str, dict[str, float]]] = {}
    current: str | None = None
    for line in text.splitlines():
        if m := re.match(r'^TABLE (I{1,3})\s*$', line.strip()):
            current = m.group(1)
            tables[current] = {}
            continue
        if current is None:
            continue
        if m := _ROW.match(line.strip()):
            name = m.group('name').strip()
            if name not in PAPER_METHODS:
                raise PaperTableError(f'{path}: table {current}: unknown method row {name!r}')
            tables[current][PAPER_METHODS[name]] = {
                k: float(m.group(k)) for k in ('bd', 'bd_ci', 'wbd', 'wbd_ci')}
        elif tables[current] and line.strip() and not line.startswith('Method'):
            current = None      # the table ended
    for name in ('I', 'II'):
        rows = tables.get(name, {})
        if set(rows) != set(PAPER_METHODS.values()):
            raise PaperTableError(f'{path}: table {name} has rows {sorted(rows)}, expected '
                                  f'{sorted(PAPER_METHODS.values())}')
    return tables


def ratios(rows: Mapping[str, float], ours: str = OURS) -> dict[str, float]:
    """Each method's BD over ours (ours left out)."""
    return {name: bd / rows[ours] for name, bd in rows.items() if name != ours}


def ratio_table(paper: Mapping[str, Mapping[str, Mapping[str, float]]],
                here: Sequence[tuple[str, str, EvaluationResult]]) -> tuple[str, dict[str, Any]]:
    """(Markdown, JSON): baseline BD / our BD in the paper's tables and in `here`'s results.

    `here` is (column title, the paper's table it corresponds to ('I' or 'II'), result).
    """
    columns: list[tuple[str, dict[str, float]]] = [
        (f'paper Table {t} ({"robot" if t == "I" else "human"})',
         ratios({m: v['bd'] for m, v in paper[t].items()})) for t in ('I', 'II')]
    for title, _table, result in here:
        if OURS in result.methods:
            columns.append((title, ratios({m: r.bd.mean for m, r in result.methods.items()
                                           if m != 'oracle'})))
    names = [m for m in PAPER_METHODS.values() if m != OURS]
    extra = sorted({m for _, col in columns for m in col} - set(names))
    lines = ['| baseline BD / our BD | ' + ' | '.join(t for t, _ in columns) + ' |',
             '| --- |' + ' --- |' * len(columns)]
    for name in names + extra:
        cells = [f'{col[name]:.2f}' if name in col else '' for _, col in columns]
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    data = {'columns': [{'title': t, 'ratios': col} for t, col in columns]}
    return '\n'.join(lines), data
