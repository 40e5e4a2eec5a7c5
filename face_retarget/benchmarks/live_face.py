"""What a person sees: the moving virtual face followed through the real graph, measured at the
face (issue 11, part 4).

A phone (this process, tcp_json) -> ingest -> calibration -> optimiser -> safety_filter ->
nikola_driver -> virtual_face (moving in real time: delays, lags, rate limits, skin play, a
60 Hz camera delivering each frame one frame late). The camera's frames are recorded here as
they arrive, on the clock that stamps the phone's sends. A person watching the robot sees the
face itself, not its camera's picture a frame later, so the figures are taken at the face: each
frame at the time it was captured, the camera's known latency (`FaceDynamics.camera_latency`,
the delay the virtual_face node gives it) before it arrived. The same figures as the camera
delivers the frames (latency included, as a lab filming the face with its own ARKit camera
would first measure them) are kept beside them, under 'delivered':

* motion to mimic: the phone holds one expression, then steps to another; the time from the
  first frame of the new one until the face's reading has covered 90% of its way
  (`evaluation.motion.motion_to_mimic`);
* tracking: a human take streamed at 60 Hz; at every camera frame the BD between the phone's
  frame now (calibrated with the user's neutral) and the face now (calibrated with the robot
  default), beside the static closed-loop BD of the same frames (each solved offline and read
  settled), the lag that minimises the BD, and the jitter of the applied commands. The
  settings are compared on one 12 s stretch; the shipped default is scored once more on
  `goal_seconds` of the take (several such stretches), with a paired block-bootstrap interval
  over time on its ratio and the ratio of each stretch, since one stretch's ratio moves by a
  few hundredths from run to run.

Each driver setting is set on the running driver through its parameters (they are honoured at
run time), so every setting meets the same graph, model and face.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from face_retarget.evaluation.live_path import PathTiming, simulate_live_path
from face_retarget.evaluation.metrics import (
    DEFAULT_BLOCK_SECONDS,
    IntervalRule,
    blendshape_distance,
)
from face_retarget.evaluation.motion import (
    Tracking,
    jitter,
    motion_to_mimic,
    percentiles,
    score_stream,
)
from face_retarget.face.arkit import calibrate
from face_retarget.face.robot import RobotDescription
from face_retarget.face.sim import VirtualFace
from face_retarget.live.smoothing import DriverSettings
from face_retarget.method.amortized import amortized_methods, has_amortized
from face_retarget.method.solver import Retargeter
from face_retarget.method.streaming import StreamSolver
from face_retarget.testing.observer import GraphObserver, TopicRecorder
from face_retarget.testing.parameters import ParameterClient
from face_retarget.testing.waiting import wait_until

RATE = 60.0            # the phone's frame rate
HOLD = 1.0             # s, each expression of the step test
REST_WINDOW = 0.25     # s, the end of a hold whose mean reading is the face "at rest" there
MIN_WAY = 0.15         # the face's way must be at least this long (L2 over the robot's shapes)

# The driver settings compared (the first one is the shipped default): the same filter without
# the lead (the previous default), the paper's, the paper's at a higher control rate, filters in
# time with less lag for the jitter and no lead, a smoother filter with a longer lead, and the
# default at a higher control rate. Every lead is stated: a row without one has lead 0.
DRIVER_SETTINGS = (
    DriverSettings(),
    DriverSettings(lead=0.0),
    DriverSettings(smoothing='paper', control_rate=20.0),
    DriverSettings(smoothing='paper', control_rate=60.0),
    DriverSettings(smoothing='first_order', time_constant=0.04, lead=0.0),
    DriverSettings(smoothing='critically_damped', time_constant=0.01, lead=0.0),
    DriverSettings(smoothing='one_euro', time_constant=0.05, one_euro_beta=5.0, lead=0.0),
    DriverSettings(smoothing='critically_damped', time_constant=0.015, lead=0.045),
    DriverSettings(control_rate=100.0),
)


@dataclass(frozen=True)
class LiveTest:
    """What is sent: poses for the step test, and a stretch of a take to track."""

    poses: np.ndarray          # (K, 52) raw phone frames, held HOLD s each in turn
    take: np.ndarray           # (M, 52) raw phone frames streamed at RATE
    neutral: np.ndarray        # (52,) the user's raw neutral (calibration)
    goal_take: np.ndarray      # (G, 52) the longer stretch the default is judged on
    stretch_seconds: float     # the length of `take`, the unit `goal_take` is cut into


def live_test(times: np.ndarray, frames: np.ndarray, neutral: np.ndarray, robot: RobotDescription,
              *, poses: int = 10, track_seconds: float = 12.0, goal_seconds: float = 48.0,
              seed: int = 5) -> LiveTest:
    """Poses: frames of the take at least 0.5 s apart, chained so that each differs clearly
    from the one before (over the robot's shapes); the take from 2 s on for tracking, for
    `track_seconds` (the settings compared) and for `goal_seconds` (the default's goal, as
    much of it as the take holds)."""
    idx = robot.blendshape_indices
    start = int(np.searchsorted(times, 2.0))
    candidates = frames[start::max(1, int(0.5 * RATE))]
    order = np.random.default_rng(seed).permutation(len(candidates))
    chain = [candidates[order[0]]]
    for k in order[1:]:
        if len(chain) == poses:
            break
        if np.abs(calibrate(candidates[k], neutral) - calibrate(chain[-1], neutral))[idx].sum() > 1.0:
            chain.append(candidates[k])
    take = frames[start:start + int(track_seconds * RATE)]
    goal = frames[start:start + int(max(goal_seconds, track_seconds) * RATE)]
    return LiveTest(np.array(chain), take, np.asarray(neutral, dtype=np.float64), goal,
                    track_seconds)


class Phone:
    """A phone on one tcp_json connection: it streams at RATE all the time, as a real one does
    (an idle connection would be closed by ingest's deadlines). Between plays it repeats its
    last frame; `play` sends frames in order and remembers when each of those left."""

    def __init__(self, connection: Any, first: np.ndarray) -> None:
        self.connection = connection
        self.sent_at: list[float] = []
        self.sent: list[np.ndarray] = []
        self._t = 0.0
        self._lock = threading.Lock()
        self._script: list[np.ndarray] = []     # frames still to play, in order
        self._played: list[float] = []          # send times of the frames played so far
        self._last = np.asarray(first, dtype=np.float64)
        self._done = threading.Event()
        self._stop = threading.Event()
        self.failure: BaseException | None = None
        self._threads = [threading.Thread(target=self._drain_answers, daemon=True),
                         threading.Thread(target=self._stream, daemon=True)]
        for thread in self._threads:
            thread.start()

    def _drain_answers(self) -> None:
        # Answers come back for every frame; they are not what is measured here, but an
        # unread socket would fill and hold up the ingest.
        try:
            while not self._stop.is_set():
                self.connection.read_answer()
        except (OSError, ConnectionError):
            pass

    def _stream(self) -> None:
        begin, k = time.monotonic(), 0
        try:
            while not self._stop.is_set():
                time.sleep(max(0.0, begin + k / RATE - time.monotonic()))
                k += 1
                with self._lock:
                    scripted = bool(self._script)
                    if scripted:
                        self._last = self._script.pop(0)
                    frame = self._last
                now = time.monotonic()
                self._t += 1 / RATE
                self.connection.send(self._t, frame)
                if scripted:
                    with self._lock:
                        self._played.append(now)
                        self.sent_at.append(now)
                        self.sent.append(frame)
                        if not self._script:
                            self._done.set()
        except (OSError, ConnectionError) as exc:
            self.failure = exc
            self._done.set()

    def play(self, frames: np.ndarray, repeat: int = 1) -> list[float]:
        """Each frame `repeat` times at RATE; the send time of each frame's first copy."""
        script = [np.asarray(f, dtype=np.float64) for f in frames for _ in range(repeat)]
        with self._lock:
            self._played = []
            self._script = script
            self._done.clear()
        if not self._done.wait(len(script) / RATE + 30.0) or self.failure is not None:
            raise RuntimeError(f'the phone could not send its frames: {self.failure!r}')
        with self._lock:
            return self._played[::repeat]

    def close(self) -> None:
        """Stop streaming and close the connection."""
        self._stop.set()
        for thread in self._threads[1:]:
            thread.join(5)
        self.connection.close()


def _mean_between(recorder: TopicRecorder, topic: str, start: float, end: float,
                  shift: float = 0.0) -> np.ndarray:
    _, rows = _frames(recorder, topic, start, end, shift)
    if not len(rows):
        raise RuntimeError(f'no {topic} frame between {start:.3f} and {end:.3f}')
    mean: np.ndarray = rows.mean(axis=0)
    return mean


def _frames(recorder: TopicRecorder, topic: str, start: float, end: float,
            shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The messages whose time (arrival minus `shift`) lies in [start, end), at that time."""
    got = [m for m in recorder.messages(topic) if start <= m.at - shift < end]
    return (np.array([m.at - shift for m in got]),
            np.stack([m.values for m in got]) if got else np.zeros((0, 0)))


def static_bd(retargeter: Retargeter, frames: np.ndarray, neutral: np.ndarray,
              face: VirtualFace) -> np.ndarray:
    """Per-frame closed-loop BD of the frames solved offline, each read settled on `face`
    (the graph's virtual face): what it would score if it did not move in time."""
    robot = retargeter.robot
    targets = calibrate(frames, neutral)
    unique, inverse = np.unique(targets, axis=0, return_inverse=True)
    observed = calibrate(face.observe(retargeter.solve(unique)), retargeter.robot_default)
    per_unique = blendshape_distance(observed, unique, robot.blendshape_indices)
    bd: np.ndarray = per_unique[np.asarray(inverse).reshape(-1)]
    return bd


def _motion(recorder: TopicRecorder, steps: list[float], idx: np.ndarray,
            shift: float) -> dict[str, float]:
    """Motion to mimic of each step, the camera's frames stamped `shift` s before arrival."""
    ends = [*steps[1:], steps[-1] + HOLD]
    motion: list[float | None] = []
    skipped = 0
    for k in range(1, len(steps)):
        before = _mean_between(recorder, 'blendshapes/observed', steps[k] - REST_WINDOW,
                               steps[k], shift)
        after = _mean_between(recorder, 'blendshapes/observed', ends[k] - REST_WINDOW, ends[k],
                              shift)
        if np.linalg.norm((after - before)[idx]) < MIN_WAY:
            skipped += 1   # the face barely moved between these two: nothing to time
            continue
        times, readings = _frames(recorder, 'blendshapes/observed', steps[k], ends[k], shift)
        motion.append(motion_to_mimic(times, readings, steps[k], before, after, indices=idx))
    return percentiles(motion) | {'skipped': float(skipped)}


def measure_setting(phone: Phone, recorder: TopicRecorder, test: LiveTest,
                    retargeter: Retargeter, static: np.ndarray,
                    camera_latency: float = 0.0) -> dict[str, Any]:
    """Steps, then the take, with whatever driver setting is running; the figures at the face
    (each camera frame at the time it was captured, `camera_latency` s before it arrived) and
    under 'delivered' as the camera delivers them."""
    idx = retargeter.robot.blendshape_indices
    steps = phone.play(test.poses, repeat=int(HOLD * RATE))
    stream = _stream(phone, test.take)
    at_face, delivered = _scored(_frames(recorder, 'blendshapes/observed', -np.inf, np.inf),
                                 stream, test, retargeter, static, camera_latency)
    begin, end = float(stream[0][0]), float(stream[0][-1])
    _, applied = _frames(recorder, 'commands/applied', begin, end)
    return {
        'camera_latency_ms': 1000 * camera_latency,
        'motion_to_mimic': _motion(recorder, steps, idx, camera_latency),
        'tracking': _tracking_json(*at_face),
        'delivered': {'motion_to_mimic': _motion(recorder, steps, idx, 0.0),
                      'tracking': _tracking_json(*delivered)},
        'jitter_per_tick': jitter(applied),
        'ticks': int(applied.shape[0]),
    }


def _stream(phone: Phone, take: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stream `take`: each frame's send time and the frames as sent."""
    first = len(phone.sent_at)
    phone.play(take)
    return np.array(phone.sent_at[first:]), np.stack(phone.sent[first:])


def _scored(camera: tuple[np.ndarray, np.ndarray], stream: tuple[np.ndarray, np.ndarray],
            test: LiveTest, retargeter: Retargeter, static: np.ndarray, latency: float
            ) -> tuple[tuple[Tracking, np.ndarray], tuple[Tracking, np.ndarray]]:
    """`score_stream` of a streamed take at the face (each camera frame `latency` s before it
    arrived) and as delivered: ((tracking, static held), (tracking, static held))."""
    calibration = test.neutral, retargeter.robot_default, retargeter.robot.blendshape_indices
    return (score_stream(camera, stream, *calibration, static, latency),
            score_stream(camera, stream, *calibration, static, 0.0))


def _tracking_json(track: Tracking, static_at: np.ndarray) -> dict[str, Any]:
    static_now = float(static_at.mean())
    return track.to_json() | {'static_bd': static_now, 'ratio_now': track.bd_now / static_now,
                              'ratio_best_lag': track.bd_best_lag / static_now}


def goal_tracking(track: Tracking, static_at: np.ndarray, stretch_seconds: float) -> dict[str, Any]:
    """The tracking figures of a long stream with the ratio's paired block-bootstrap interval
    over time (BD now and static BD resampled on the same blocks of frames; blocks of
    DEFAULT_BLOCK_SECONDS, at most half a stretch) and the ratio of each `stretch_seconds`
    stretch of it."""
    times = track.frame_times
    block_seconds = min(DEFAULT_BLOCK_SECONDS, stretch_seconds / 2)
    ratio = IntervalRule.recording(times, block_seconds, 'the tracked stream').ratio_interval(
        track.bd_now_per_frame, static_at)
    stretch = np.floor((times - times[0]) / stretch_seconds).astype(np.int64)
    # a last stretch of less than half the length is too short to stand for one
    keep = [k for k in np.unique(stretch)
            if (times[stretch == k][-1] - times[stretch == k][0]) >= stretch_seconds / 2]
    stretches = [float(track.bd_now_per_frame[stretch == k].mean() / static_at[stretch == k].mean())
                 for k in keep]
    return _tracking_json(track, static_at) | {
        'seconds': float(times[-1] - times[0]), 'ratio_interval': ratio.to_json(),
        'block_seconds': block_seconds,
        'stretch_seconds': stretch_seconds, 'stretch_ratios': stretches}


def measure_live_face(
    domain_id: int, connect: Callable[[], Any], retargeter: Retargeter, test: LiveTest,
    face: VirtualFace, drivers: Sequence[DriverSettings] = DRIVER_SETTINGS,
    optimiser: Sequence[dict[str, Any]] = (), goal: bool = False,
) -> list[dict[str, Any]]:
    """Every driver setting with the optimiser as started, then each optimiser variant
    (parameters set at run time, e.g. {'warm_start': 'paper'}) with the default driver.
    With `goal`, the first setting also streams `test.goal_take`: its run gets
    'goal_tracking' (`goal_tracking`).

    `connect()` opens a tcp_json connection to the graph's ingest (calibrated already);
    `face` is a copy of the graph's virtual face, for the static BD.
    """
    observer = GraphObserver(domain_id, name='live_face_observer', background=True)
    params = ParameterClient(observer.node, None)
    recorder = observer.recorder(sensor=['blendshapes/observed'], command=['commands/applied'],
                                 latched=['calibration/neutral'])
    static = static_bd(retargeter, test.take, test.neutral, face)
    # What a person sees is the face itself; the camera is only how it is measured here. So
    # each frame is scored at the time it was captured, its known latency before it arrived
    # (the same the virtual_face node delays it by), and as delivered beside it.
    latency = face.dynamics.camera_latency
    runs: list[dict[str, Any]] = []
    phone = Phone(connect(), test.neutral)    # holds the user's neutral for calibration
    try:
        if not recorder.wait_for_publishers(30):
            raise RuntimeError('the live face observer matched no publisher of its topics')
        # The graph was calibrated for the end-to-end run's take, another session's neutral:
        # this user calibrates, as a person starting a session would, so that the graph is
        # asked for exactly the targets it is scored on.
        calibrate_graph(observer)
        neutral_error = _graph_neutral_error(observer, recorder, test.neutral)
        plan: list[tuple[DriverSettings, dict[str, Any]]] = [(d, {}) for d in drivers]
        plan += [(drivers[0], o) for o in optimiser]
        for driver, variant in plan:
            params.set_all('nikola_driver', **_driver_params(driver))
            params.set_all('optimiser', **(_DEFAULT_OPTIMISER | variant))
            phone.play(test.poses[:1], repeat=int(RATE))   # settle on the first pose
            result = measure_setting(phone, recorder, test, retargeter, static, latency)
            if goal and not runs:
                long_static = static_bd(retargeter, test.goal_take, test.neutral, face)
                stream = _stream(phone, test.goal_take)   # then the frames it brought
                long_face, long_delivered = _scored(
                    _frames(recorder, 'blendshapes/observed', -np.inf, np.inf), stream, test,
                    retargeter, long_static, latency)
                result['goal_tracking'] = goal_tracking(*long_face, test.stretch_seconds) | {
                    'delivered': goal_tracking(*long_delivered, test.stretch_seconds)}
            runs.append({'driver': asdict(driver), 'driver_text': driver.describe(),
                         'optimiser': variant, 'neutral_error': neutral_error} | result)
    finally:
        phone.close()
        observer.close()
    return runs


def calibrate_graph(observer: GraphObserver, timeout: float = 30.0) -> str:
    """Press the graph's calibrate button (std_srvs/Trigger) while the phone holds the
    neutral; asked again while it refuses (a frame of the previous stream in its window), for
    up to `timeout` s. Its answer; RuntimeError if it never calibrated."""
    from std_srvs.srv import Trigger

    client = observer.node.create_client(Trigger, 'calibrate')
    if not observer.wait_until(client.service_is_ready, timeout):
        raise RuntimeError('the live face found no calibrate service')
    answers: list[Any] = []

    def calibrated() -> bool:
        future = client.call_async(Trigger.Request())
        if not observer.wait_until(future.done, timeout):
            raise RuntimeError('calibrate did not answer')
        answers.append(future.result())
        return bool(answers[-1].success)

    if not wait_until(calibrated, timeout, step=0.1):
        raise RuntimeError(f'calibration refused: {answers[-1].message}')
    return str(answers[-1].message)


def _graph_neutral_error(observer: GraphObserver, recorder: TopicRecorder,
                         neutral: np.ndarray, timeout: float = 10.0) -> float:
    """Largest |graph's neutral - `neutral`| once calibration/neutral (latched) says the new
    one; the last one heard if it never matches within float32 precision."""
    def matches() -> bool:
        got = recorder.messages('calibration/neutral')
        return bool(got) and float(np.abs(got[-1].values - neutral).max()) < 1e-6

    observer.wait_until(matches, timeout)
    got = recorder.messages('calibration/neutral')
    return float(np.abs(got[-1].values - neutral).max()) if got else float('inf')


# The optimiser node's defaults for what the variants change (set back after each).
_DEFAULT_OPTIMISER: dict[str, Any] = {'warm_start': 'best'}


def _driver_params(driver: DriverSettings) -> dict[str, Any]:
    values = asdict(driver)
    return {k: values[k] for k in ('control_rate', 'smoothing', 'time_constant', 'lead',
                                   'one_euro_beta', 'ema_alpha', 'interpolation_steps')}


def solved_stream(retargeter: Retargeter, method: str, targets: np.ndarray,
                  warm_start: str = '') -> tuple[np.ndarray, int]:
    """(N, C) the commands the optimiser node's `method` gives for `targets` fed one at a
    time in order, and how many of adam's warm starts it kept (`warm_start`, default the
    node's; adam carries state from frame to frame, the amortized methods keep none: 0)."""
    if method == 'adam':
        solver = StreamSolver(retargeter, mode=warm_start or _DEFAULT_OPTIMISER['warm_start'])
        return np.stack([solver.solve(t) for t in targets]), solver.warm_kept
    one_pass = amortized_methods(retargeter.bundle)[method]
    return np.stack([one_pass(t[None, :])[0] for t in targets]), 0


def simulated_tracking(commands: np.ndarray, test: LiveTest, retargeter: Retargeter,
                       static: np.ndarray, fresh_face: Callable[[], VirtualFace],
                       driver: DriverSettings, timing: PathTiming | None = None,
                       seeds: Sequence[int] = (0, 1)) -> dict[str, Any]:
    """The table's 12 s stretch through `evaluation.live_path` (no ROS) with `driver`:
    the tracking ratio at the face and as delivered, averaged over `seeds` (phases and
    jitter), beside the graph's own figures."""
    send = np.arange(len(test.take)) / RATE
    ratios = []   # (at the face, as delivered) per seed
    for seed in seeds:
        face = fresh_face()
        captured, frames = simulate_live_path(send, commands, face, driver, timing, seed)
        latency = face.dynamics.camera_latency   # frames arrive that late, as on the graph
        ratios.append([track.bd_now / float(static_at.mean()) for track, static_at in _scored(
            (captured + latency, frames), (send, test.take), test, retargeter, static, latency)])
    at_face, delivered = np.mean(ratios, axis=0)
    return {'ratio_now': float(at_face), 'ratio_delivered': float(delivered),
            'seeds': len(seeds), 'timing': asdict(timing or PathTiming())}


def stream_accuracy(retargeter: Retargeter, frames: np.ndarray, neutral: np.ndarray,
                    face: VirtualFace, modes: Sequence[str] = ('best', 'paper')) -> dict[str, Any]:
    """The optimiser node's solvers fed the take's frames in order (every frame, ROS-free):
    amortized_refine (when the model has the network) and each warm start mode of adam, their
    closed-loop BD on `face` beside the offline method's on the same frames."""
    robot = retargeter.robot
    targets = calibrate(frames, neutral)

    def bd(commands: np.ndarray) -> float:
        observed = calibrate(face.observe(commands), retargeter.robot_default)
        return float(blendshape_distance(observed, targets, robot.blendshape_indices).mean())

    offline = bd(retargeter.solve(targets))
    out: dict[str, Any] = {'frames': len(frames), 'offline_bd': offline, 'modes': {}}
    # (row, node method, warm start): amortized_refine when the model has the network
    plan = [('amortized_refine', 'amortized_refine', '')] if has_amortized(retargeter.bundle) else []
    plan += [(mode, 'adam', mode) for mode in modes]
    for row, method, mode in plan:
        start = time.perf_counter()
        commands, kept = solved_stream(retargeter, method, targets, mode)
        ms = 1000 * (time.perf_counter() - start) / len(targets)
        score = bd(commands)
        out['modes'][row] = {'bd': score, 'ratio': score / offline, 'ms_per_frame': ms,
                             'warm_kept': kept}
    return out
