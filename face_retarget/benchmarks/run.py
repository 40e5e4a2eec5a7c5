"""`run_bench`: all the measurements behind `face-retarget bench`, as one results dict."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from face_retarget.benchmarks.end_to_end import bench_end_to_end
from face_retarget.benchmarks.live_face import (
    DRIVER_SETTINGS,
    HOLD,
    RATE,
    live_test,
    measure_live_face,
    simulated_tracking,
    solved_stream,
    static_bd,
    stream_accuracy,
)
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
from face_retarget.data.livelink import read_livelink_csv
from face_retarget.evaluation.live_path import PathTiming
from face_retarget.face.arkit import calibrate
from face_retarget.face.robot import RobotDescription, load_robot
from face_retarget.face.sim import VirtualFace, make_virtual_face
from face_retarget.live.calibration import take_neutral
from face_retarget.live.smoothing import DriverSettings
from face_retarget.method import amortized as amz
from face_retarget.method.model import ModelBundle, load_model
from face_retarget.method.solver import load_retargeter
from face_retarget.method.streaming import live_method


def _end_to_end(model: str | Path, human: list[str], bundle: ModelBundle, quick: bool,
                enabled: bool, live: LiveFaceRunner | None,
                sim_parameters: str | None = None) -> dict[str, Any]:
    """Once per optimiser method: `adam` (the paper's optimisation) and, when the model has
    the network, `amortized_refine` (one pass plus a few steps, the frame-rate configuration).
    `live` measures the moving face on each method's graph too."""
    if not enabled:
        return {'status': 'not measured (--no-end-to-end)'}
    if not human:
        return {'status': 'not measured: needs a human take (--human CSV) to send'}
    methods = ['adam'] + (['amortized_refine'] if amz.has_amortized(bundle) else [])
    # Once more with every core kept busy by a spinning process: how the shipped default
    # (adam) holds up on a machine that is not quiet.
    return bench_end_to_end(model, human[0], methods, quick=quick, loaded_methods=['adam'],
                            busy=os.cpu_count() or 1, live_face=live,
                            face_params={'sim_parameters': sim_parameters} if sim_parameters else None)


class LiveFaceRunner:
    """The live-face measurement of one graph per optimiser method, on the last human take:
    every driver setting with the optimiser's default method for this model
    (`method.streaming.live_method`), the default driver with the other methods (and adam's
    paper warm start)."""

    def __init__(self, model: str | Path, robot: RobotDescription, take: str | Path,
                 quick: bool, say: Callable[[str], None], sim_parameters: str | None = None) -> None:
        rec = read_livelink_csv(take)
        self.neutral = take_neutral(rec.times, rec.blendshapes)
        self.test = live_test(rec.times, rec.blendshapes, self.neutral, robot,
                              poses=4 if quick else 10, track_seconds=3.0 if quick else 12.0,
                              goal_seconds=6.0 if quick else 48.0)
        self.retargeter = load_retargeter(model, robot=robot)
        self.default_method = live_method('auto', self.retargeter.bundle)
        # the robot as given, not the model file's copy: that one does not know where its sim
        # file is
        self.robot, self.sim_parameters = robot, sim_parameters
        self.face = self.graph_face()
        self.quick, self.say = quick, say
        self.source = (f'{Path(take).name}: {len(self.test.poses)} poses held {HOLD:g} s each, '
                       f'then {len(self.test.take) / RATE:g} s of the take from 2 s on')
        self.goal_source = (f'{len(self.test.goal_take) / RATE:g} s of {Path(take).name} from '
                            f'2 s on, in stretches of {self.test.stretch_seconds:g} s')

    def __call__(self, method: str, domain_id: int, connect: Callable[[], Any]) -> dict[str, Any]:
        """Measure on the running graph whose optimiser runs `method`."""
        drivers = DRIVER_SETTINGS[:2 if self.quick else None] if method == self.default_method \
            else DRIVER_SETTINGS[:1]
        variants = [{'warm_start': 'paper'}] if method == 'adam' else []
        self.say(f'bench: the live face, optimiser {method}, {len(drivers) + len(variants)} '
                 'settings ...')
        return {'runs': measure_live_face(domain_id, connect, self.retargeter, self.test,
                                          self.face, drivers, variants,
                                          goal=method == self.default_method)}

    def simulate(self, e2e: dict[str, Any]) -> None:
        """Every driver setting measured on each method's graph once more through the ROS-free
        simulation of the live path (`evaluation.live_path`), with that graph's own measured
        60 Hz stream latency (to the phone's acknowledgement: one DDS hop and a TCP answer
        past the driver's input, a slight overestimate): each such run gets 'simulated'."""
        for method, run in (e2e.get('runs') or {}).items():
            runs = [r for r in ((run.get('then') or {}).get('runs') or []) if not r['optimiser']]
            stream = run.get('stream') or {}
            if runs and stream.get('n'):
                timing = PathTiming.from_latency(stream['median_ms'] / 1000,
                                                 stream['p99_ms'] / 1000)
                self.simulate_runs(method, runs, timing)

    def simulate_runs(self, method: str, runs: list[dict[str, Any]],
                      timing: PathTiming | None = None) -> None:
        """`runs`' driver settings with `method` through the simulation, each on a fresh
        copy of the graph's face: run['simulated']."""
        static = static_bd(self.retargeter, self.test.take, self.neutral, self.graph_face())
        commands, _ = solved_stream(self.retargeter, method,
                                    calibrate(self.test.take, self.neutral))
        for run in runs:
            run['simulated'] = simulated_tracking(commands, self.test, self.retargeter, static,
                                                  self.graph_face,
                                                  DriverSettings(**run['driver']), timing)

    def graph_face(self) -> VirtualFace:
        """A fresh copy of the graph's virtual_face node's face: the robot's own sim file (or
        `sim_parameters`), camera seed 0."""
        return make_virtual_face(self.robot, seed=0, params_path=self.sim_parameters)

    def stream_accuracy(self) -> dict[str, Any]:
        """The optimiser's solver on every frame of the take, against the offline method."""
        frames = self.test.take[: 120 if self.quick else len(self.test.take)]
        return stream_accuracy(self.retargeter, frames, self.neutral, self.face) | {
            'source': self.source, 'default_method': self.default_method}


def trainer_description(metadata: dict[str, Any]) -> str:
    """Who trained a model's surrogate and how, from what its file records under 'training'."""
    training = metadata.get('training') or {}
    if not training:
        return 'an unrecorded trainer'
    parts = [str(training.get('trainer', 'face_retarget training (trainer not recorded)'))]
    best = (training.get('best') or {}).get('config') or {}
    if best:
        parts.append(f'h{best.get("hidden")} d{best.get("depth")} lr{best.get("lr")} '
                     f'b{best.get("batch")} chosen from {len(training.get("grid") or [])} config(s)')
    if 'seconds' in training:
        parts.append(f'{training["seconds"]} s on {training.get("device", "?")}')
    return ', '.join(parts)


def run_bench(model: str | Path, argv: list[str], *, robot: str | None = None,
              human: Sequence[str] = (), device: str = 'cpu', threads: int = 1, seed: int = 987,
              face_seed: int = 11, quick: bool = False, end_to_end: bool = True,
              live_face: bool = True, sim_parameters: str | None = None,
              say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every measurement of BENCHMARKS.md; `argv` is the command line recorded in the report.

    `human` takes (Live Link Face CSV) add human BD rows, the warm-start stream and the
    end-to-end run through the ROS graph and the live face (`live_face`, on the last take);
    `quick` uses tiny sizes (a smoke run); `sim_parameters` is the moving face's sim file
    (default the robot's own): the same face, other dynamics."""
    if device == 'cuda' and not torch.cuda.is_available():
        raise ValueError('--device cuda: no CUDA device is available to torch here')
    if threads < 1:
        raise ValueError('--threads must be at least 1')
    if sim_parameters and not Path(sim_parameters).is_file():
        raise ValueError(f'--sim-parameters {sim_parameters}: no such file')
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
    live = (LiveFaceRunner(model, face_robot, human[-1], quick, say, sim_parameters)
            if human and live_face and end_to_end else None)
    accuracy = None
    if live is not None:
        say('bench: the live solver on every frame of the take ...')
        accuracy = live.stream_accuracy()
    e2e = _end_to_end(model, human, bundle, quick, end_to_end, live, sim_parameters)
    if live is not None:
        say('bench: the live path simulated without ROS, each setting ...')
        live.simulate(e2e)
    context['load_after'] = os.getloadavg() if hasattr(os, 'getloadavg') else None
    arch = bundle.surrogate.config
    meta_am = bundle.metadata.get(amz.AMORTIZED_KEY) or {}
    provenance = f'surrogate trained by {trainer_description(bundle.metadata)}; ' + (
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
        'end_to_end': e2e,
        'live_face': {'source': live.source if live else None,
                      'goal_source': live.goal_source if live else None,
                      'stream_accuracy': accuracy,
                      'default_method': live.default_method if live else None,
                      'status': 'measured' if live else (
                          'not measured: needs --human and the end-to-end graph'
                          if live_face else 'not measured (--no-live-face)')},
    }
