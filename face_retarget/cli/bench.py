"""`bench`: how fast retargeting is, measured in one process on one model; writes BENCHMARKS.md.

Everything is compared with the plain loop, `core.solver.adam_solve` (torch.optim.Adam on the
surrogate, autograd every step, written the obvious way), on the same model, targets and
thread count, in the same process. Samples of the two are interleaved so that a change in the
machine's load hits both alike. BD is measured in closed loop: the commands are made safe,
sent to a fresh virtual face with the same seed for every method, read back, calibrated with
the robot default and compared with the target (sum of absolute errors over the robot's
blendshapes, the paper's BD).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from face_retarget.cli.common import CliError
from face_retarget.core import amortized as amz
from face_retarget.core.calibration import calibrate, take_neutral
from face_retarget.core.evaluation import closed_loop
from face_retarget.core.fast_solver import (
    numba_available,
    solve_normalised_np,
    surrogate_distance,
    surrogate_weights,
)
from face_retarget.core.livelink import read_livelink_csv
from face_retarget.core.machine import machine_markdown
from face_retarget.core.metrics import blendshape_distance
from face_retarget.core.model import ModelBundle, load_model
from face_retarget.core.robot import RobotDescription, load_robot
from face_retarget.core.sim import make_virtual_face
from face_retarget.core.solver import DEFAULT_LR, DEFAULT_STEPS, Retargeter, adam_solve


@dataclass
class BenchSizes:
    """How much to measure; `quick` sizes keep a test run to seconds."""

    latency_plain: int = 30        # plain-loop solves at batch 1 (about 0.1 s each)
    latency_fast: int = 200        # fast-solver solves at batch 1
    throughput_batch: int = 2000
    bd_targets: int = 300          # robot-like and human targets for BD
    amortized_frames: int = 500    # batch-1 calls for the amortized latencies
    sequence_frames: int = 300     # consecutive human frames (5 s at 60 fps) for warm starts
    warm_steps: int = 20
    steps: int = DEFAULT_STEPS
    refine_steps: int = amz.DEFAULT_REFINE_STEPS

    @classmethod
    def quick(cls) -> BenchSizes:
        return cls(latency_plain=3, latency_fast=5, throughput_batch=40, bd_targets=12,
                   amortized_frames=10, sequence_frames=8, warm_steps=3, steps=20, refine_steps=3)


def timing_stats(seconds: np.ndarray | list[float]) -> dict[str, float]:
    """Median and 99th percentile in milliseconds (linear interpolation), and the count."""
    s = np.asarray(seconds, dtype=np.float64) * 1e3
    if s.size == 0:
        raise ValueError('no timing samples')
    return {'median_ms': float(np.median(s)), 'p99_ms': float(np.percentile(s, 99)), 'n': int(s.size)}


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def robot_mask(robot: RobotDescription) -> np.ndarray:
    mask = np.zeros(52, dtype=np.float32)
    mask[robot.blendshape_indices] = 1.0
    return mask


def robot_like_targets(bundle: ModelBundle, face_robot: RobotDescription, n: int,
                       seed: int) -> np.ndarray:
    """Calibrated readings of the virtual face for fresh random commands (the paper's rule)."""
    rng = np.random.default_rng([seed, 5])
    commands = face_robot.sample_commands(rng, n)
    face = make_virtual_face(face_robot, seed=seed)
    return calibrate(face.observe(commands), bundle.robot_default)


def human_targets(paths: list[str], n: int) -> np.ndarray:
    """Calibrated frames of Live Link Face takes: neutral from the take's first second (10
    frames at 0.1 s), then n frames spread evenly over all takes."""
    frames = []
    for path in paths:
        rec = read_livelink_csv(path)
        neutral = take_neutral(rec.times, rec.blendshapes)
        frames.append(calibrate(rec.blendshapes, neutral))
    allf = np.concatenate(frames)
    return allf[np.linspace(0, len(allf) - 1, min(n, len(allf))).astype(int)]


def human_sequence(path: str, n: int, start: float = 2.0) -> np.ndarray:
    """n consecutive calibrated frames of a take from `start` seconds (after its calibration)."""
    rec = read_livelink_csv(path)
    neutral = take_neutral(rec.times, rec.blendshapes)
    first = int(np.searchsorted(rec.times, start))
    frames = calibrate(rec.blendshapes[first:first + n], neutral)
    if len(frames) < 2:
        raise CliError(f'{path}: fewer than 2 frames after {start} s')
    return frames


def closed_loop_bd(bundle: ModelBundle, face_robot: RobotDescription, normalised: np.ndarray,
                   targets: np.ndarray, face_seed: int) -> float:
    """Mean BD of normalised commands on a fresh virtual face (same seed: same camera noise)."""
    commands = bundle.robot.make_safe(bundle.robot.denormalise(normalised))
    observed = closed_loop(make_virtual_face(face_robot, seed=face_seed), commands,
                           bundle.robot_default)
    return float(blendshape_distance(observed, targets, bundle.robot.blendshape_indices).mean())


def _start(bundle: ModelBundle, n: int) -> np.ndarray:
    return np.repeat(bundle.robot.normalise(bundle.robot.rest)[None, :], n, axis=0).astype(np.float32)


def plain_solve(bundle: ModelBundle, targets: np.ndarray, steps: int, device: str = 'cpu') -> np.ndarray:
    """The baseline: core.solver.adam_solve, the plain torch.optim.Adam loop."""
    surrogate = bundle.surrogate.to(device)
    with torch.enable_grad():
        x = adam_solve(
            surrogate,
            torch.as_tensor(np.clip(targets, 0, 1), dtype=torch.float32, device=device),
            torch.as_tensor(_start(bundle, len(targets)), device=device),
            steps=steps, lr=DEFAULT_LR, projection='final',
            blendshape_mask=torch.as_tensor(robot_mask(bundle.robot), device=device),
        )
    return x.cpu().numpy()


def fast_solve(bundle: ModelBundle, targets: np.ndarray, steps: int, kernel: str = 'auto',
               device: str = 'cpu', x0: np.ndarray | None = None) -> np.ndarray:
    return solve_normalised_np(
        surrogate_weights(bundle.surrogate), np.clip(targets, 0, 1),
        _start(bundle, len(targets)) if x0 is None else x0,
        steps=steps, lr=DEFAULT_LR, projection='final', blendshape_mask=robot_mask(bundle.robot),
        kernel=kernel, device=device,
    )


def bench_latency(bundle: ModelBundle, targets: np.ndarray, sizes: BenchSizes) -> dict[str, Any]:
    """Batch 1, `steps` steps: plain loop vs fast solver, interleaved; and their distances."""
    fast_per_plain = max(1, sizes.latency_fast // sizes.latency_plain)
    fast_solve(bundle, targets[:1], 2)                 # compile / load the kernel first
    plain_solve(bundle, targets[:1], 2)
    plain_t, fast_t, plain_d, fast_d = [], [], [], []
    mask = robot_mask(bundle.robot)
    for i in range(sizes.latency_plain):
        t = targets[i % len(targets)][None, :]
        dt, xp = _timed(lambda t=t: plain_solve(bundle, t, sizes.steps))
        plain_t.append(dt)
        plain_d.append(surrogate_distance(bundle.surrogate, t, xp, mask)[0])
        for _ in range(fast_per_plain):
            dt, xf = _timed(lambda t=t: fast_solve(bundle, t, sizes.steps))
            fast_t.append(dt)
        fast_d.append(surrogate_distance(bundle.surrogate, t, xf, mask)[0])
    plain, fast = timing_stats(plain_t), timing_stats(fast_t)
    return {
        'plain': plain, 'fast': fast, 'ratio': plain['median_ms'] / fast['median_ms'],
        'kernel': 'numba' if numba_available() else 'torch',
        'plain_distance': float(np.mean(plain_d)), 'fast_distance': float(np.mean(fast_d)),
    }


def bench_throughput(bundle: ModelBundle, targets: np.ndarray, steps: int, device: str,
                     rounds: int = 2) -> dict[str, Any]:
    """Targets solved per second at one large batch: plain loop vs fast solver (torch kernel),
    interleaved, best of `rounds` each (load from other work only ever slows a run down)."""
    n = len(targets)
    fast_solve(bundle, targets[:2], 2, kernel='torch', device=device)
    plain_solve(bundle, targets[:2], 2, device=device)

    def run(fn: Callable[[], Any]) -> float:
        start = time.perf_counter()
        fn()
        if device != 'cpu':
            torch.cuda.synchronize()
        return time.perf_counter() - start

    t_plain, t_fast = [], []
    for _ in range(rounds):
        t_plain.append(run(lambda: plain_solve(bundle, targets, steps, device=device)))
        t_fast.append(run(lambda: fast_solve(bundle, targets, steps, kernel='torch', device=device)))
    return {
        'batch': n, 'device': device, 'plain_per_s': n / min(t_plain), 'fast_per_s': n / min(t_fast),
        'ratio': min(t_plain) / min(t_fast), 'rounds': rounds,
    }


def bench_amortized(bundle: ModelBundle, face_robot: RobotDescription, sets: dict[str, np.ndarray],
                    sizes: BenchSizes, face_seed: int) -> dict[str, Any]:
    """Latency at batch 1 and closed-loop BD of surrogate_adam, amortized, amortized_refine."""
    rows: dict[str, dict[str, Any]] = {}
    # surrogate_adam is the method as shipped: the Retargeter's defaults from the model file
    # (start strategy, projection, skin-aware phase) on the fast kernel, not a bare loop.
    retargeter = Retargeter(bundle, steps=sizes.steps)
    methods: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        'surrogate_adam': retargeter.solve_normalised,
    }
    if amz.has_amortized(bundle):
        methods['amortized'] = lambda t: amz.amortized_solve(bundle, t)
        methods['amortized_refine'] = lambda t: amz.amortized_refine_solve(
            bundle, t, steps=sizes.refine_steps)
    frames = np.concatenate(list(sets.values()))
    times: dict[str, list[float]] = {name: [] for name in methods}
    for solve in methods.values():
        solve(frames[:1])                                 # warm up
    # Methods take turns in blocks of frames: load from other work hits them alike, while
    # within a block each runs as it would alone in a node (its weights stay in cache).
    block = max(1, min(50, sizes.amortized_frames // 10))
    for first in range(0, sizes.amortized_frames, block):
        for name, solve in methods.items():
            for i in range(first, min(first + block, sizes.amortized_frames)):
                frame = frames[i % len(frames)][None, :]
                times[name].append(_timed(lambda f=solve, t=frame: f(t))[0])
    for name, solve in methods.items():
        row: dict[str, Any] = {'latency': timing_stats(times[name])}
        for set_name, targets in sets.items():
            x = solve(targets)
            row[f'bd_{set_name}'] = closed_loop_bd(bundle, face_robot, x, targets, face_seed)
            row[f'sd_{set_name}'] = float(surrogate_distance(
                bundle.surrogate, targets, x, robot_mask(bundle.robot)).mean())
        rows[name] = row
    return rows


def bench_sequence(bundle: ModelBundle, face_robot: RobotDescription, frames: np.ndarray,
                   sizes: BenchSizes, face_seed: int) -> dict[str, Any]:
    """A live stream, frame by frame at batch 1: cold starts (the Retargeter's default start)
    against temporal warm starts from the previous frame's solution, and the amortized methods."""
    retargeter = Retargeter(bundle, steps=sizes.steps)

    def cold(t, prev):
        return retargeter.solve_normalised(t)

    def warm(steps):
        return lambda t, prev: retargeter.solve_normalised(t, x0=prev, steps=steps)

    methods: dict[str, Callable] = {
        f'surrogate_adam, cold start ({sizes.steps} steps)': cold,
        f'surrogate_adam, warm start ({sizes.steps} steps)': warm(sizes.steps),
        f'surrogate_adam, warm start ({sizes.warm_steps} steps)': warm(sizes.warm_steps),
    }
    if amz.has_amortized(bundle):
        methods['amortized'] = lambda t, prev: amz.amortized_solve(bundle, t)
        methods[f'amortized_refine ({sizes.refine_steps} steps)'] = \
            lambda t, prev: amz.amortized_refine_solve(bundle, t, steps=sizes.refine_steps)
    rows: dict[str, dict[str, Any]] = {}
    for name, solve in methods.items():
        solve(frames[:1], None)                          # warm up
        prev, out, times = None, [], []
        for i in range(len(frames)):
            dt, x = _timed(lambda i=i, f=solve, p=prev: f(frames[i:i + 1], p))
            times.append(dt)
            out.append(x[0])
            prev = x.astype(np.float32)
        x = np.array(out)
        commands = bundle.robot.make_safe(bundle.robot.denormalise(x))
        rows[name] = {
            'latency': timing_stats(times),
            'bd': closed_loop_bd(bundle, face_robot, x, frames, face_seed),
            'jitter': float(np.abs(np.diff(commands, axis=0)).mean()),
        }
    return rows


def _e2e_status(result: dict[str, Any]) -> str:
    paced, stream = result['paced'], result['stream']
    return (
        f'paced (answer before next frame): median {paced["median_ms"]:.1f} ms, p99 '
        f'{paced["p99_ms"]:.1f} ms over {paced["n"]} frames; 60 Hz stream: median '
        f'{stream["median_ms"]:.1f} ms, p99 {stream["p99_ms"]:.1f} ms over {stream["n"]} of '
        f'{stream["sent"]} frames (first third median {result["stream_first_third"]["median_ms"]:.1f}'
        f' ms, last third {result["stream_last_third"]["median_ms"]:.1f} ms)'
    )


def bench_end_to_end(args: argparse.Namespace, bundle: ModelBundle) -> dict[str, Any]:
    """Response time through the real ROS graph (face_retarget.end_to_end), driven by the
    first human take: its calibration frame as the neutral, then its frames in order. Once
    per optimiser method: `adam` (the paper's optimisation) and, when the model has the
    network, `amortized_refine` (one pass plus a few steps, the frame-rate configuration)."""
    if args.no_end_to_end:
        return {'status': 'not measured (--no-end-to-end)'}
    if not args.human:
        return {'status': 'not measured: needs a human take (--human CSV) to send'}
    from face_retarget.end_to_end import measure_end_to_end

    rec = read_livelink_csv(args.human[0])
    neutral = take_neutral(rec.times, rec.blendshapes)
    first = int(np.searchsorted(rec.times, 2.0))
    count = 240 if args.quick else 1320   # the first 120 warm the graph up
    frames = rec.blendshapes[first:first + count]
    methods = ['adam'] + (['amortized_refine'] if amz.has_amortized(bundle) else [])
    runs = {m: measure_end_to_end(args.model, neutral, frames, optimiser_params={'method': m})
            for m in methods}
    best = min(runs, key=lambda m: runs[m]['stream']['median_ms'])
    result = dict(runs[best])
    result['method'] = best
    result['runs'] = runs
    result['status'] = ' | '.join(f'optimiser method {m}: {_e2e_status(r)}' for m, r in runs.items())
    return result


# ---- report -----------------------------------------------------------------------------------
def machine_context(argv: list[str], device: str) -> dict[str, Any]:
    """core.machine's description of the machine, plus what matters for timings here."""
    ctx: dict[str, Any] = {'command': 'face-retarget ' + ' '.join(shlex.quote(a) for a in argv),
                           'machine': machine_markdown(), 'device': device,
                           'numpy': np.__version__}
    try:
        import numba

        ctx['numba'] = numba.__version__
    except ImportError:
        ctx['numba'] = 'not installed (the torch kernel serves batch 1)'
    ctx['load_before'] = os.getloadavg() if hasattr(os, 'getloadavg') else None
    return ctx


def _ms(stats: dict[str, float]) -> str:
    return f'{stats["median_ms"]:.3g} / {stats["p99_ms"]:.3g}'


def render(results: dict[str, Any]) -> str:
    ctx = results['context']
    lat = results['latency']
    load = ctx.get('load_before'), ctx.get('load_after')
    lines = [
        '# Benchmarks',
        '',
        f'Generated by `{ctx["command"]}`. Regenerate it, never edit it by hand.',
        '',
        *(['**Quick run (--quick): tiny sizes and 20 steps, a smoke test, not a benchmark.**', '']
          if results.get('quick') else []),
        ctx['machine'],
        f'- **numpy / numba**: {ctx["numpy"]} / {ctx["numba"]}',
        f'- **load average** (1/5/15 min) before: {_load(load[0])}, after: {_load(load[1])} '
        '(the machine is shared: absolute times drift with its load, read the ratios)',
        f'- **model**: `{results["model"]}`, surrogate {results["architecture"]}; {results["provenance"]}',
        f'- **solver kernels** (section Solver): {results["steps"]} Adam steps, lr {DEFAULT_LR}, '
        'projection final, from the rest pose; baseline = `core.solver.adam_solve` (the plain '
        'torch.optim.Adam loop), same process, model, targets and thread count, samples '
        'interleaved. Elsewhere surrogate_adam is the method as shipped: the Retargeter with '
        "the model file's solver defaults (start, projection, skin-aware phase) on the fast kernel",
        '',
        '## Solver',
        '',
        '| measurement | plain loop | fast solver | ratio |',
        '| --- | --- | --- | --- |',
        f'| latency, batch 1, 1 thread: median / p99 ms | {_ms(lat["plain"])} | {_ms(lat["fast"])} '
        f'({lat["kernel"]} kernel) | **{lat["ratio"]:.1f}x** |',
        f'| final surrogate distance (mean over the latency targets) | {lat["plain_distance"]:.5f} '
        f'| {lat["fast_distance"]:.5f} | |',
    ]
    for tp in results['throughput']:
        lines.append(
            f'| throughput, batch {tp["batch"]} on {tp["device"]}: targets/s | {tp["plain_per_s"]:.0f} '
            f'| {tp["fast_per_s"]:.0f} (torch kernel) | {tp["ratio"]:.1f}x |')
    if results['throughput']:
        lines.append('')
        lines.append(f'Throughput: best of {results["throughput"][0]["rounds"]} interleaved runs each.')
    am = results['amortized']
    sets = results['target_sets']
    lines += [
        '',
        '## Amortized retargeting',
        '',
        'BD: closed loop on the virtual face (lower is better); surrogate distance: the solver\'s '
        'objective. Latency at batch 1, one frame per call, the methods taking turns in blocks of frames. '
        + '; '.join(f'{k}: {v}' for k, v in sets.items()) + '.',
        '',
        '| method | latency median / p99 ms | ' + ' | '.join(
            f'BD {k} | surrogate distance {k}' for k in sets) + ' |',
        '| --- | --- | ' + ' | '.join('--- | ---' for _ in sets) + ' |',
    ]
    for name, row in am.items():
        label = name if name != 'amortized_refine' else f'amortized_refine ({results["refine_steps"]} steps)'
        lines.append(f'| {label} | {_ms(row["latency"])} | ' + ' | '.join(
            f'{row[f"bd_{k}"]:.4f} | {row[f"sd_{k}"]:.5f}' for k in sets) + ' |')
    if 'amortized' not in am:
        lines.append('')
        lines.append('The model file has no amortized network: add it with '
                     '`face-retarget train-amortized --model MODEL --bags BAG`.')
    else:
        base = am['surrogate_adam']
        lines.append('')
        for name in ('amortized', 'amortized_refine'):
            row = am[name]
            rel = ', '.join(f'BD {k} {100 * (row[f"bd_{k}"] / base[f"bd_{k}"] - 1):+.1f}%' for k in sets)
            lines.append(f'- {name} vs surrogate_adam: {rel}; time '
                         f'{row["latency"]["median_ms"] / base["latency"]["median_ms"]:.3f} of the fast '
                         f'surrogate_adam, {row["latency"]["median_ms"] / lat["plain"]["median_ms"]:.4f} '
                         'of the plain loop')
    if results['sequence']:
        lines += [
            '',
            '## A live stream: temporal warm start',
            '',
            f'{results["sequence_source"]}, solved one frame at a time as the optimiser node does. '
            'Warm start: Adam starts from the previous frame\'s (unrounded) solution instead of the '
            'Retargeter\'s default start. Jitter: mean |change| of the safe commands between '
            'frames, actuator units.',
            '',
            '| method | latency median / p99 ms | BD | jitter |',
            '| --- | --- | --- | --- |',
        ]
        for name, row in results['sequence'].items():
            lines.append(f'| {name} | {_ms(row["latency"])} | {row["bd"]:.4f} | {row["jitter"]:.2f} |')
    e2e = results['end_to_end']
    lines += ['', '## End-to-end response (ROS graph, separate processes)', '',
              'A client sends frames of the first human take to blendshape_ingest over tcp_json and '
              'times each acknowledgement carrying the safe commands (ingest -> calibration -> '
              'optimiser -> safety_filter -> ingest, DDS between processes; driver and virtual face '
              'running too). 120 frames warm the graph up first.', '']
    for method, run in (e2e.get('runs') or {'': e2e}).items():
        label = f'optimiser method `{method}`: ' if method else ''
        lines.append(f'- {label}{_e2e_status(run) if "paced" in run else run["status"]}')
    lines.append('')
    lines += ['## Goals of issue 5, checked on the numbers above', ''] + [f'- {g}' for g in goals(results)]
    lines.append('')
    return '\n'.join(lines)


def goals(results: dict[str, Any]) -> list[str]:
    """Each goal of the issue with the measured value and whether it was met."""
    def verdict(ok: bool) -> str:
        return 'met' if ok else '**not met**'

    lat = results['latency']
    rel = abs(lat['fast_distance'] - lat['plain_distance']) / max(lat['plain_distance'], 1e-12)
    out = [
        f'fast solver >= 15x the plain loop at batch 1: {lat["ratio"]:.1f}x, {verdict(lat["ratio"] >= 15)}',
        f'same final surrogate distance: {lat["fast_distance"]:.5f} vs {lat["plain_distance"]:.5f} '
        f'({100 * rel:.2f}% apart), {verdict(rel < 0.01)}',
    ]
    am = results['amortized']
    if 'amortized' in am:
        base, one, ref = am['surrogate_adam'], am['amortized'], am['amortized_refine']
        sets = [k[3:] for k in base if k.startswith('bd_')]
        ms = one['latency']['median_ms']
        out.append(f'amortized under 0.5 ms per frame at batch 1: median {ms:.3f} ms, {verdict(ms < 0.5)}')
        ok = all(one[f'bd_{k}'] <= 1.05 * base[f'bd_{k}'] for k in sets)
        out.append('amortized BD within 5% of surrogate_adam (or below): ' + ', '.join(
            f'{k} {one[f"bd_{k}"]:.3f} vs {base[f"bd_{k}"]:.3f}' for k in sets) + f', {verdict(ok)}')
        share = ref['latency']['median_ms'] / base['latency']['median_ms']
        ok = all(ref[f'bd_{k}'] <= base[f'bd_{k}'] for k in sets) and share <= 0.1
        out.append('amortized_refine BD at or below surrogate_adam in a tenth of its time: ' + ', '.join(
            f'{k} {ref[f"bd_{k}"]:.3f} vs {base[f"bd_{k}"]:.3f}' for k in sets)
            + f', time {share:.3f} of the fast solver\'s '
            f'({ref["latency"]["median_ms"] / lat["plain"]["median_ms"]:.4f} of the plain loop\'s), '
            f'{verdict(ok)}')
    else:
        out.append('amortized goals: not measured (no amortized network in the model file)')
    e2e = results['end_to_end']
    if 'paced' in e2e:
        med, p99 = e2e['paced']['median_ms'], e2e['paced']['p99_ms']
        smed, sp99 = e2e['stream']['median_ms'], e2e['stream']['p99_ms']
        ok = max(med, smed) < 10 and max(p99, sp99) < 25
        out.append(f'end-to-end median < 10 ms, p99 < 25 ms (optimiser method {e2e["method"]}): '
                   f'paced {med:.1f} / {p99:.1f} ms, '
                   f'60 Hz stream {smed:.1f} / {sp99:.1f} ms, {verdict(ok)}')
    else:
        out.append(f'end-to-end median < 10 ms, p99 < 25 ms: {e2e["status"]}')
    return out


def _load(value) -> str:
    return 'n/a' if value is None else '/'.join(f'{v:.2f}' for v in value)


def run_bench(args: argparse.Namespace, argv: list[str]) -> dict[str, Any]:
    if args.device == 'cuda' and not torch.cuda.is_available():
        raise CliError('--device cuda: no CUDA device is available to torch here')
    if args.threads < 1:
        raise CliError('--threads must be at least 1')
    torch.set_num_threads(args.threads)
    sizes = BenchSizes.quick() if args.quick else BenchSizes()
    face_robot = load_robot(args.robot)
    bundle = load_model(args.model, robot=face_robot)
    context = machine_context(argv, args.device)
    robot_t = robot_like_targets(bundle, face_robot, max(sizes.bd_targets, sizes.throughput_batch),
                                 args.seed)
    sets = {'robot': robot_t[: sizes.bd_targets]}
    set_notes = {'robot': f'{sizes.bd_targets} calibrated readings of the virtual face for fresh '
                          f'random commands (seed {args.seed})'}
    if args.human:
        sets['human'] = human_targets(args.human, sizes.bd_targets)
        set_notes['human'] = (f'{len(sets["human"])} calibrated frames spread over '
                              + ', '.join(Path(p).name for p in args.human))
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    say('bench: solver latency at batch 1 ...')
    latency = bench_latency(bundle, robot_t, sizes)
    say('bench: throughput ...')
    throughput = [bench_throughput(bundle, robot_t[: sizes.throughput_batch], sizes.steps, 'cpu')]
    if args.device == 'cuda':
        throughput.append(bench_throughput(bundle, robot_t[: sizes.throughput_batch], sizes.steps, 'cuda'))
        bundle.surrogate.to('cpu')
    say('bench: amortized ...')
    amortized_rows = bench_amortized(bundle, face_robot, sets, sizes, args.face_seed)
    sequence = None
    if args.human:
        say('bench: human stream (warm starts) ...')
        sequence = bench_sequence(bundle, face_robot, human_sequence(args.human[0], sizes.sequence_frames),
                                  sizes, args.face_seed)
    context['load_after'] = os.getloadavg() if hasattr(os, 'getloadavg') else None
    arch = bundle.surrogate.config
    meta_am = bundle.metadata.get(amz.AMORTIZED_KEY) or {}
    provenance = f'surrogate trained by {bundle.metadata.get("trainer", "an unrecorded trainer")}; ' + (
        f'amortized network {meta_am["architecture"]["depth"]}x{meta_am["architecture"]["hidden"]}, '
        f'{meta_am.get("steps")} steps on {meta_am.get("train_targets")} training targets + synthetic'
        if meta_am else 'no amortized network')
    return {
        'provenance': provenance,
        'quick': bool(args.quick),
        'context': context,
        'model': str(args.model),
        'architecture': f'{arch["depth"]}x{arch["hidden"]} {arch["activation"]}, '
                        f'{arch["num_actuators"]} actuators',
        'steps': sizes.steps,
        'refine_steps': sizes.refine_steps,
        'latency': latency,
        'throughput': throughput,
        'amortized': amortized_rows,
        'sequence': sequence,
        'sequence_source': (f'{sizes.sequence_frames} consecutive frames of {Path(args.human[0]).name} '
                            'from 2 s on') if args.human else None,
        'target_sets': set_notes,
        'end_to_end': bench_end_to_end(args, bundle),
    }


def _argv(args: argparse.Namespace) -> list[str]:
    """The command line that reproduces this run (options as parsed)."""
    argv = ['bench', '--model', str(args.model), '--device', args.device, '--out', str(args.out),
            '--threads', str(args.threads), '--seed', str(args.seed), '--face-seed', str(args.face_seed)]
    if args.robot:
        argv += ['--robot', args.robot]
    if args.human:
        argv += ['--human', *args.human]
    if args.quick:
        argv.append('--quick')
    return argv


def cmd_bench(args: argparse.Namespace) -> int:
    results = run_bench(args, _argv(args))
    text = render(results)
    Path(args.out).write_text(text)
    print(text)
    print(f'wrote {args.out}', file=sys.stderr)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'bench', help='measure solver, amortized and throughput speed; write BENCHMARKS.md')
    p.add_argument('--model', required=True, metavar='MODEL', help='model file')
    p.add_argument('--device', choices=('cpu', 'cuda'), default='cpu',
                   help='cuda adds throughput rows on the GPU (CPU is always measured)')
    p.add_argument('--out', default='BENCHMARKS.md', metavar='PATH', help='report (default BENCHMARKS.md)')
    p.add_argument('--robot', metavar='PATH', default=None,
                   help="robot description of the virtual face (default: the package's nikola)")
    p.add_argument('--human', nargs='*', default=[], metavar='CSV',
                   help='Live Link Face CSV takes for human BD rows')
    p.add_argument('--threads', type=int, default=1, help='torch threads (default 1)')
    p.add_argument('--seed', type=int, default=987, help='seed of the robot-like targets')
    p.add_argument('--face-seed', type=int, default=11, help='seed of the virtual face for BD')
    p.add_argument('--quick', action='store_true', help='tiny sizes (a smoke run, not a benchmark)')
    p.add_argument('--quiet', action='store_true')
    p.add_argument('--no-end-to-end', action='store_true',
                   help='skip the end-to-end measurement through the ROS graph')
    p.set_defaults(func=cmd_bench)
