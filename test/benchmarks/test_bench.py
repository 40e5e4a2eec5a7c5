"""`face-retarget bench`: correct measurements and a complete report (no timing assertions)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from support.speed_helpers import quick_model

from face_retarget.benchmarks.solver import (
    closed_loop_bd,
    fast_solve,
    plain_solve,
    robot_like_targets,
    timing_stats,
)
from face_retarget.cli import main
from face_retarget.face.robot import load_robot
from face_retarget.method.model import load_model

HUMAN = Path('data/human-arkit/alex_rom_3.csv')   # in the shared data


@pytest.fixture(scope='module')
def models(tmp_path_factory):
    out = tmp_path_factory.mktemp('bench')
    plain, bag = quick_model(out, samples=400, epochs=10, hidden=16, depth=1)
    extended = out / 'with_amortized.pt'
    assert main(['train-amortized', '--model', str(plain), '--bags', str(bag), '--out', str(extended),
                 '--steps', '20', '--batch', '32', '--hidden', '16', '--depth', '1', '--quiet']) == 0
    return {'plain': plain, 'amortized': extended, 'dir': out}


def test_timing_stats():
    stats = timing_stats(np.arange(1, 101) / 1e3)        # 1 .. 100 ms
    assert stats == {'median_ms': pytest.approx(50.5), 'p99_ms': pytest.approx(99.01), 'n': 100}
    with pytest.raises(ValueError):
        timing_stats([])


def test_closed_loop_bd_is_zero_for_the_commands_that_made_the_targets(models):
    bundle = load_model(models['plain'])
    robot = load_robot()
    targets = robot_like_targets(bundle, robot, 20, seed=5)
    commands = robot.sample_commands(np.random.default_rng([5, 5]), 20)   # the same draw
    # the same face seed replays the same camera noise: the loop closes exactly
    assert closed_loop_bd(bundle, robot, robot.normalise(commands), targets, face_seed=5) == 0.0
    rest = np.repeat(robot.normalise(robot.rest)[None], 20, axis=0)
    assert closed_loop_bd(bundle, robot, rest, targets, face_seed=5) > 0.1


def test_baseline_and_fast_solver_agree(models):
    bundle = load_model(models['plain'])
    targets = robot_like_targets(bundle, load_robot(), 3, seed=1)
    np.testing.assert_allclose(fast_solve(bundle, targets, 10), plain_solve(bundle, targets, 10),
                               atol=2e-5)


def _number(pattern: str, text: str) -> list[float]:
    match = re.search(pattern, text)
    assert match, pattern
    return [float(g) for g in match.groups()]


# The end-to-end part runs the whole graph in node processes.
@pytest.mark.data
@pytest.mark.process
@pytest.mark.graph
def test_bench_writes_a_complete_consistent_report(models, tmp_path, capsys, shared):
    out = tmp_path / 'BENCHMARKS.md'
    # two takes: the end-to-end run streams the first, the live face the last, another
    # session with its own neutral
    assert main(['bench', '--model', str(models['amortized']), '--quick', '--quiet',
                 '--out', str(out), '--human', str(shared / HUMAN),
                 str(shared / HUMAN.with_name('alex_rom_4.csv'))]) == 0
    text = out.read_text()
    assert capsys.readouterr().out.strip() == text.strip()
    assert text.startswith('# Benchmarks')
    for needle in ('face-retarget bench --model', '**torch threads**: 1', f'**torch**: {torch.__version__}',
                   'load average', '## Solver', 'throughput, batch 40 on cpu', '## Amortized',
                   '| amortized |', '| amortized_refine (3 steps) |', 'BD human', '## End-to-end',
                   'alex_rom_3.csv', '## A live stream', 'warm start (3 steps)', '## Goals of issue 5',
                   'fast solver >= 15x the plain loop at batch 1:', 'amortized under 0.5 ms',
                   # every optimiser method measured end to end is held to the goal
                   'end-to-end median < 10 ms, p99 < 25 ms (optimiser method adam):',
                   'end-to-end median < 10 ms, p99 < 25 ms (optimiser method amortized_refine):',
                   # and once more with every core busy (reported, not held to the goal)
                   'optimiser method `adam`, under load: paced',
                   # the live face: both driver settings measured at the face, and its goals
                   '## The live face: what a person sees', 'alex_rom_4.csv: 4 poses',
                   '## Goals of issue 11', 'motion to mimic median <= 150 ms',
                   'tracking BD <= 1.25x static', 'the live default (amortized_refine) within 5%'):
        assert needle in text, needle
    # the ratio to three decimals: two hid which side of 1.25 a run of 1.2545 was on
    # judged on the longer stream (two stretches when quick), with its paired interval
    ratio, low, high = _number(r'tracking BD <= 1\.25x static: (\d\.\d{3})x \[(\d\.\d{3}), '
                               r'(\d\.\d{3})\] over \d+ s of the take \(the ', text)
    assert low <= ratio <= high
    stretches = _number(r'each stretch: ([\d.]+), ([\d.]+); best lag', text)
    assert min(stretches) <= ratio <= max(stretches)
    # at the face (frames at capture), and the same as the camera delivered them
    d_ratio, d_low, d_high = _number(r'at the face; as delivered: (\d\.\d{3})x \[(\d\.\d{3}), '
                                     r'(\d\.\d{3})\] over \d+ s', text)
    assert d_low <= d_ratio <= d_high
    assert 'At the face: tracking BD' in text and '. As delivered: tracking BD' in text
    assert 'streamed once more for the tracking goal: 6 s of alex_rom_4.csv' in text
    # the live face's graph was calibrated on the live take's neutral, not the first take's
    error, = _number(r"largest difference between the graph's neutral and the take's "
                     r"([\d.e+-]+)\.", text)
    assert error < 1e-6
    live = re.findall(r'^\| (adam|amortized_refine)[^|]* \| ([^|]+) \| (\d+) / (\d+) \((\d+)',
                      text, flags=re.M)
    # quick, with the network in the model file: adam with the default driver, then its paper
    # warm start; two driver settings with amortized_refine, the optimiser's default here: the
    # default and the same without its lead
    assert [(m, d) for m, d, *_ in live] == [
        ('adam', 'first_order tau 15 ms, lead 30 ms at 60 Hz'),
        ('adam', 'first_order tau 15 ms, lead 30 ms at 60 Hz'),
        ('amortized_refine', 'first_order tau 15 ms, lead 30 ms at 60 Hz'),
        ('amortized_refine', 'first_order tau 15 ms at 60 Hz')]
    assert '| adam (warm_start paper) |' in text and '| amortized_refine (default) |' in text
    for _, _, p50, p90, n in live:
        assert 0 < int(p50) <= int(p90) < 2000 and int(n) >= 1   # the face did follow
    delivered = re.findall(r'^\| (?:adam|amortized_refine)[^|]* \| [^|]+ \| \d+ / \d+ \(\d+\); '
                           r'(\d+) \| [^|]+ \| [\d.]+ \(([\d.]+)\) \|', text, flags=re.M)
    assert len(delivered) == len(live)
    assert all(int(p50) > 0 and float(ratio) > 0 for p50, ratio in delivered)
    # every driver setting simulated without ROS beside it; the optimiser variant is not
    simulated = re.findall(r'^\| (adam|amortized_refine)([^|]*) \|.* \| ([\d.]+ \([\d.]+\))? \|$',
                           text, flags=re.M)
    assert [(m, bool(sim)) for m, _, sim in simulated] == [
        ('adam', True), ('adam', False), ('amortized_refine', True), ('amortized_refine', True)]
    plain_med, _, fast_med, _, ratio = _number(
        r'latency, batch 1, 1 thread: median / p99 ms \| ([\d.e+-]+) / ([\d.e+-]+) \| '
        r'([\d.e+-]+) / ([\d.e+-]+) \(\w+ kernel\) \| \*\*([\d.]+)x', text)
    assert ratio == pytest.approx(plain_med / fast_med, rel=0.1)     # 3 significant digits shown
    d_plain, d_fast = _number(r'final surrogate distance .*? \| ([\d.]+) \| ([\d.]+)', text)
    assert d_fast == pytest.approx(d_plain, abs=2e-4)
    rows = re.findall(r'^\| (surrogate_adam(?:_paper)?|amortized|amortized_refine[^|]*) \| '
                      r'([\d.e+-]+) / ([\d.e+-]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|$',
                      text, flags=re.M)
    assert [r[0].split()[0] for r in rows] == ['surrogate_adam', 'surrogate_adam_paper', 'amortized',
                                               'amortized_refine']
    for row in rows:
        median, p99 = float(row[1]), float(row[2])
        assert 0 < median <= p99
        assert all(float(v) >= 0 for v in row[3:])


def test_bench_without_amortized_network_says_how_to_add_it(models, tmp_path):
    out = tmp_path / 'B.md'
    assert main(['bench', '--model', str(models['plain']), '--quick', '--quiet', '--out', str(out)]) == 0
    text = out.read_text()
    assert '| surrogate_adam |' in text and '| amortized |' not in text
    assert 'face-retarget train-amortized' in text
    # the trainer the model file records under 'training', not 'an unrecorded trainer'
    assert 'surrogate trained by face_retarget.method.training.fit_model (torch ' in text
    assert 'chosen from 1 config(s)' in text and 'unrecorded' not in text


@pytest.mark.data
def test_the_live_face_runs_on_another_sim_file(models, tmp_path, shared):
    import yaml

    from face_retarget.benchmarks.run import LiveFaceRunner
    from face_retarget.face.sim import sim_parameters_path

    robot = load_robot()
    params = yaml.safe_load(Path(sim_parameters_path(robot)).read_text())
    params['dynamics']['default']['time_constant'] = 0.05
    slow = tmp_path / 'slow_sim.yaml'
    slow.write_text(yaml.safe_dump(params))
    default = LiveFaceRunner(models['amortized'], robot, shared / HUMAN, True, print)
    runner = LiveFaceRunner(models['amortized'], robot, shared / HUMAN, True, print, str(slow))
    tau = runner.face.dynamics.time_constant
    assert 0.05 in tau and not np.array_equal(tau, default.face.dynamics.time_constant)


@pytest.mark.data
def test_the_live_path_simulation_rates_each_driver_setting(models, shared):
    from dataclasses import asdict

    from face_retarget.benchmarks.run import LiveFaceRunner
    from face_retarget.evaluation.live_path import PathTiming
    from face_retarget.live.smoothing import DriverSettings

    # the full 12 s stretch: the quick one's 3 s hardly move
    runner = LiveFaceRunner(models['amortized'], load_robot(), shared / HUMAN, False, print)
    runs = [{'driver': asdict(DriverSettings()), 'optimiser': {}},
            {'driver': asdict(DriverSettings(smoothing='paper', control_rate=20.0)),
             'optimiser': {}}]
    timing = PathTiming.from_latency(0.008, 0.020)
    runner.simulate_runs('amortized_refine', runs, timing)
    for sim in (run['simulated'] for run in runs):
        # the camera's latency only adds lag: as delivered is not closer than at the face
        assert 0 < sim['ratio_now'] <= sim['ratio_delivered'] + 0.02
        assert sim['seeds'] == 2 and sim['timing'] == asdict(timing)
    # (that lag and latency are what the simulation adds is test_live_path's: this test
    # model's commands hardly follow the take, so its ratios hardly depend on the lag)


def test_bench_input_errors_are_one_line(models, tmp_path, capsys):
    assert main(['bench', '--model', str(tmp_path / 'nope.pt'), '--quick']) == 2
    assert 'no such model file' in capsys.readouterr().err
    assert main(['bench', '--model', str(models['plain']), '--quick', '--threads', '0']) == 2
    assert '--threads must be at least 1' in capsys.readouterr().err
    assert main(['bench', '--model', str(models['plain']), '--quick',
                 '--sim-parameters', str(tmp_path / 'none.yaml')]) == 2
    assert 'none.yaml: no such file' in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(['bench', '--model', str(models['plain']), '--quick', '--device', 'cuda',
                     '--out', str(tmp_path / 'c.md')]) == 2
        err = capsys.readouterr().err
        assert 'no CUDA device' in err and err.count('\n') == 1
    else:  # pragma: no cover - on a GPU machine the CUDA rows must appear
        assert main(['bench', '--model', str(models['plain']), '--quick', '--quiet', '--device', 'cuda',
                     '--out', str(tmp_path / 'c.md')]) == 0
        assert 'on cuda' in (tmp_path / 'c.md').read_text()
