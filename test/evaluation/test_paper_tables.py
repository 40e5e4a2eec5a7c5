"""evaluation.paper_tables: the paper's Tables I and II read from its text, and the ratios."""

from __future__ import annotations

import numpy as np
import pytest

from face_retarget.evaluation.closed_loop import EvaluationResult, MethodResult
from face_retarget.evaluation.metrics import mean_ci
from face_retarget.evaluation.paper_tables import PaperTableError, paper_tables, ratio_table


@pytest.mark.data
def test_both_tables_are_read_from_the_papers_text(shared):
    tables = paper_tables(shared / 'paper' / 'retargeting-paper.txt')
    assert tables['I']['inverse_nn'] == {'bd': 2.598, 'bd_ci': 0.078, 'wbd': 4.425, 'wbd_ci': 0.207}
    assert tables['I']['surrogate_adam']['bd'] == 1.233
    assert tables['II']['random']['bd'] == 4.634 and tables['II']['surrogate_adam']['wbd'] == 3.581


def test_a_table_missing_rows_is_refused(tmp_path):
    text = tmp_path / 'paper.txt'
    text.write_text('TABLE I\nMethod\tBD\twBD\nRandom\t2.0 ± 0.1\t3.0 ± 0.2\n\nTABLE II\n')
    with pytest.raises(PaperTableError, match='table I has rows'):
        paper_tables(text)


def _result(bds: dict[str, float]) -> EvaluationResult:
    result = EvaluationResult('Robot face (sim): x', 3)
    for name, bd in bds.items():
        ci = mean_ci(np.full(3, bd))
        result.methods[name] = MethodResult(ci, ci, 0.0, np.zeros(52))
    return result


def test_ratios_are_each_baselines_bd_over_ours_there_and_here():
    paper = {t: {m: {'bd': bd, 'bd_ci': 0, 'wbd': 0, 'wbd_ci': 0}
                 for m, bd in (('random', 4.0), ('nearest_neighbour', 3.0),
                               ('linear_regression', 2.5), ('inverse_nn', 3.5),
                               ('surrogate_adam', 2.0))} for t in ('I', 'II')}
    here = _result({'random': 9.0, 'linear_regression': 1.5, 'inverse_nn': 1.2,
                    'surrogate_adam_paper': 1.8, 'surrogate_adam': 1.0, 'oracle': 0.3})
    table, data = ratio_table(paper, [('default face, robot', 'I', here)])
    assert '| inverse_nn | 1.75 | 1.75 | 1.20 |' in table
    assert '| surrogate_adam_paper |  |  | 1.80 |' in table
    assert '| nearest_neighbour | 1.50 | 1.50 |  |' in table and 'oracle' not in table
    assert data['columns'][2]['ratios']['random'] == 9.0
