"""`run_bench`: all the measurements behind `face-retarget bench`, as one results dict."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from face_retarget.benchmarks.end_to_end import bench_end_to_end
from face_retarget.benchmarks.report import machine_context
from face_retarget.benchmarks.solver import (
    BenchSizes,
    bench_amortized,
    bench_latency,
    bench_sequence,
    bench_throughput,
    human_sequence,
    human_targets,
    robot_like_targets,
)
from face_retarget.face.robot import load_robot
from face_retarget.method import amortized as amz
from face_retarget.method.model import ModelBundle, load_model


def _end_to_end(model: str | Path, human: list[str], bundle: ModelBundle, quick: bool,
                enabled: bool) -> dict[str, Any]:
    """Once per optimiser method: `adam` (the paper's optimisation) and, when the model has
    the network, `amortized_refine` (one pass plus a few steps, the frame-rate configuration)."""
    if not enabled:
        return {'status': 'not measured (--no-end-to-end)'}
    if not human:
        return {'status': 'not measured: needs a human take (--human CSV) to send'}
    methods = ['adam'] + (['amortized_refine'] if amz.has_amortized(bundle) else [])
    # Once more with every core kept busy by a spinning process: how the shipped default
    # (adam) holds up on a machine that is not quiet.
    return bench_end_to_end(model, human[0], methods, quick=quick, loaded_methods=['adam'],
                            busy=os.cpu_count() or 1)


def run_bench(model: str | Path, argv: list[str], *, robot: str | None = None,
              human: Sequence[str] = (), device: str = 'cpu', threads: int = 1, seed: int = 987,
              face_seed: int = 11, quick: bool = False, end_to_end: bool = True,
              say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every measurement of BENCHMARKS.md; `argv` is the command line recorded in the report.

    `human` takes (Live Link Face CSV) add human BD rows, the warm-start stream and the
    end-to-end run through the ROS graph; `quick` uses tiny sizes (a smoke run)."""
    if device == 'cuda' and not torch.cuda.is_available():
        raise ValueError('--device cuda: no CUDA device is available to torch here')
    if threads < 1:
        raise ValueError('--threads must be at least 1')
    say = say or (lambda message: None)
    human = list(human)
    torch.set_num_threads(threads)
    sizes = BenchSizes.quick() if quick else BenchSizes()
    face_robot = load_robot(robot)
    bundle = load_model(model, robot=face_robot)
    context = machine_context(argv, device)
    robot_t = robot_like_targets(bundle, face_robot, max(sizes.bd_targets, sizes.throughput_batch),
                                 seed)
    sets = {'robot': robot_t[: sizes.bd_targets]}
    set_notes = {'robot': f'{sizes.bd_targets} calibrated readings of the virtual face for fresh '
                          f'random commands (seed {seed})'}
    if human:
        sets['human'] = human_targets(human, sizes.bd_targets)
        set_notes['human'] = (f'{len(sets["human"])} calibrated frames spread over '
                              + ', '.join(Path(p).name for p in human))
    say('bench: solver latency at batch 1 ...')
    latency = bench_latency(bundle, robot_t, sizes)
    say('bench: throughput ...')
    throughput = [bench_throughput(bundle, robot_t[: sizes.throughput_batch], sizes.steps, 'cpu')]
    if device == 'cuda':
        throughput.append(bench_throughput(bundle, robot_t[: sizes.throughput_batch], sizes.steps, 'cuda'))
        bundle.surrogate.to('cpu')
    say('bench: amortized ...')
    amortized_rows = bench_amortized(bundle, face_robot, sets, sizes, face_seed)
    sequence = None
    if human:
        say('bench: human stream (warm starts) ...')
        sequence = bench_sequence(bundle, face_robot, human_sequence(human[0], sizes.sequence_frames),
                                  sizes, face_seed)
    context['load_after'] = os.getloadavg() if hasattr(os, 'getloadavg') else None
    arch = bundle.surrogate.config
    meta_am = bundle.metadata.get(amz.AMORTIZED_KEY) or {}
    provenance = f'surrogate trained by {bundle.metadata.get("trainer", "an unrecorded trainer")}; ' + (
        f'amortized network {meta_am["architecture"]["depth"]}x{meta_am["architecture"]["hidden"]}, '
        f'{meta_am.get("steps")} steps on {meta_am.get("train_targets")} training targets + synthetic'
        if meta_am else 'no amortized network')
    return {
        'provenance': provenance,
        'quick': bool(quick),
        'context': context,
        'model': str(model),
        'architecture': f'{arch["depth"]}x{arch["hidden"]} {arch["activation"]}, '
                        f'{arch["num_actuators"]} actuators',
        'steps': sizes.steps,
        'refine_steps': sizes.refine_steps,
        'latency': latency,
        'throughput': throughput,
        'amortized': amortized_rows,
        'sequence': sequence,
        'sequence_source': (f'{sizes.sequence_frames} consecutive frames of {Path(human[0]).name} '
                            'from 2 s on') if human else None,
        'target_sets': set_notes,
        'end_to_end': _end_to_end(model, human, bundle, quick, end_to_end),
    }
