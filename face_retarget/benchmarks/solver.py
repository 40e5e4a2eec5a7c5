"""Solver-side measurements of `face-retarget bench`, in one process on one model.

Everything is compared with the plain loop, `method.solver.reference.adam_solve` (torch.optim.Adam on the
surrogate, autograd every step, written the obvious way), on the same model, targets and
thread count, in the same process. Samples of the two are interleaved so that a change in the
machine's load hits both alike. BD is measured in closed loop: the commands are made safe,
sent to a fresh virtual face with the same seed for every method, read back, calibrated with
the robot default and compared with the target (sum of absolute errors over the robot's
blendshapes, the paper's BD).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, TypeVar

import numpy as np
import torch

from face_retarget.data.livelink import read_livelink_csv
from face_retarget.evaluation.closed_loop import closed_loop
from face_retarget.evaluation.metrics import blendshape_distance
from face_retarget.face.arkit import calibrate
from face_retarget.face.robot import RobotDescription
from face_retarget.face.sim import make_virtual_face
from face_retarget.live.calibration import take_neutral
from face_retarget.method import amortized as amz
from face_retarget.method.model import ModelBundle
from face_retarget.method.solver.fast import numba_available, solve_normalised_np
from face_retarget.method.solver.objective import surrogate_distance
from face_retarget.method.solver.paper import paper_retargeter
from face_retarget.method.solver.reference import adam_solve
from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.solver.settings import DEFAULT_LR, DEFAULT_STEPS
from face_retarget.method.solver.weights import surrogate_weights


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
        """Sizes that keep a test run to seconds."""
        return cls(latency_plain=3, latency_fast=5, throughput_batch=40, bd_targets=12,
                   amortized_frames=10, sequence_frames=8, warm_steps=3, steps=20, refine_steps=3)


def timing_stats(seconds: np.ndarray | list[float]) -> dict[str, float]:
    """Median and 99th percentile in milliseconds (linear interpolation), and the count."""
    s = np.asarray(seconds, dtype=np.float64) * 1e3
    if s.size == 0:
        raise ValueError('no timing samples')
    return {'median_ms': float(np.median(s)), 'p99_ms': float(np.percentile(s, 99)), 'n': int(s.size)}


_Result = TypeVar('_Result')
# A live-stream method: (frame (1, 52), the previous frame's normalised commands) -> commands.
SequenceMethod = Callable[[np.ndarray, np.ndarray | None], np.ndarray]


def _timed(fn: Callable[[], _Result]) -> tuple[float, _Result]:
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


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
        raise ValueError(f'{path}: fewer than 2 frames after {start} s')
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
    """The baseline: method.solver.reference.adam_solve, the plain torch.optim.Adam loop."""
    surrogate = bundle.surrogate.to(device)
    with torch.enable_grad():
        x = adam_solve(
            surrogate,
            torch.as_tensor(np.clip(targets, 0, 1), dtype=torch.float32, device=device),
            torch.as_tensor(_start(bundle, len(targets)), device=device),
            steps=steps, lr=DEFAULT_LR, projection='final',
            blendshape_mask=torch.as_tensor(bundle.robot.blendshape_mask, device=device),
        )
    return x.cpu().numpy()


def fast_solve(bundle: ModelBundle, targets: np.ndarray, steps: int, kernel: str = 'auto',
               device: str = 'cpu', x0: np.ndarray | None = None) -> np.ndarray:
    """The fast solver from the paper's rest start (or `x0`), on numpy arrays: normalised (N, C)."""
    return solve_normalised_np(
        surrogate_weights(bundle.surrogate), np.clip(targets, 0, 1),
        _start(bundle, len(targets)) if x0 is None else x0,
        steps=steps, lr=DEFAULT_LR, projection='final', blendshape_mask=bundle.robot.blendshape_mask,
        kernel=kernel, device=device,
    )


def bench_latency(bundle: ModelBundle, targets: np.ndarray, sizes: BenchSizes) -> dict[str, Any]:
    """Batch 1, `steps` steps: plain loop vs fast solver, interleaved; and their distances."""
    fast_per_plain = max(1, sizes.latency_fast // sizes.latency_plain)
    fast_solve(bundle, targets[:1], 2)                 # compile / load the kernel first
    plain_solve(bundle, targets[:1], 2)
    plain_t, fast_t, plain_d, fast_d = [], [], [], []
    mask = bundle.robot.blendshape_mask
    for i in range(sizes.latency_plain):
        t = targets[i % len(targets)][None, :]
        dt, xp = _timed(partial(plain_solve, bundle, t, sizes.steps))
        plain_t.append(dt)
        plain_d.append(surrogate_distance(bundle.surrogate, xp, t, mask)[0])
        for _ in range(fast_per_plain):
            dt, xf = _timed(partial(fast_solve, bundle, t, sizes.steps))
            fast_t.append(dt)
        fast_d.append(surrogate_distance(bundle.surrogate, xf, t, mask)[0])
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
    """Latency at batch 1 and closed-loop BD of surrogate_adam, the paper's recipe,
    amortized and amortized_refine."""
    rows: dict[str, dict[str, Any]] = {}
    # surrogate_adam is the method as shipped: the Retargeter's defaults from the model file
    # (start strategy, projection, skin-aware phase) on the fast kernel, not a bare loop.
    retargeter = Retargeter(bundle, steps=sizes.steps)
    methods: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        'surrogate_adam': retargeter.solve_normalised,
    }
    train = bundle.extra_state.get('train_set')
    if train:
        # the paper's recipe beside the default (evaluation's surrogate_adam_paper), its
        # learning rate chosen by the surrogate distance on the model's training targets
        paper = dataclasses.replace(paper_retargeter(retargeter, train['y'].numpy()).retargeter,
                                    steps=sizes.steps)
        methods['surrogate_adam_paper'] = lambda t: np.clip(paper.solve_normalised(t), -1.0, 1.0)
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
                times[name].append(_timed(partial(solve, frame))[0])
    for name, solve in methods.items():
        row: dict[str, Any] = {'latency': timing_stats(times[name])}
        for set_name, targets in sets.items():
            x = solve(targets)
            row[f'bd_{set_name}'] = closed_loop_bd(bundle, face_robot, x, targets, face_seed)
            row[f'sd_{set_name}'] = float(surrogate_distance(
                bundle.surrogate, x, targets, bundle.robot.blendshape_mask).mean())
        rows[name] = row
    return rows


def bench_sequence(bundle: ModelBundle, face_robot: RobotDescription, frames: np.ndarray,
                   sizes: BenchSizes, face_seed: int) -> dict[str, Any]:
    """A live stream, frame by frame at batch 1: cold starts (the Retargeter's default start)
    against temporal warm starts from the previous frame's solution, and the amortized methods."""
    retargeter = Retargeter(bundle, steps=sizes.steps)

    def cold(t: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
        return retargeter.solve_normalised(t)

    def warm(steps: int) -> SequenceMethod:
        return lambda t, prev: retargeter.solve_normalised(t, x0=prev, steps=steps)

    methods: dict[str, SequenceMethod] = {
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
        prev: np.ndarray | None = None
        out: list[np.ndarray] = []
        times: list[float] = []
        for i in range(len(frames)):
            dt, x = _timed(partial(solve, frames[i:i + 1], prev))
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
