"""What every node shares: QoS per stream, Float32MultiArray conversion, parameters that are
read-only or honoured when set, and the one `main()` (`run_node`)."""

from __future__ import annotations

import signal
import sys
import threading
import weakref
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float32MultiArray, MultiArrayDimension

from face_retarget.face.arkit import ARKIT_NAMES, NUM_BLENDSHAPES
from face_retarget.face.robot import RobotDescription
from face_retarget.live.ingest import RANGE_TOLERANCE, WarningThrottle

# The 60 Hz blendshape streams: best effort, shallow. A late frame is worth nothing, a newer
# one is coming; a reliable stream would queue stale frames behind a slow link.
SENSOR_QOS = qos_profile_sensor_data
# Commands: reliable, so a command is not lost to a dropped packet; shallow, since only the
# newest matters.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
# The neutral is state, not a stream: latched so late joiners get the current one.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

BLENDSHAPES = 'blendshapes'
ACTUATORS = 'actuators'


class StartupError(RuntimeError):
    """A node that cannot start with its parameters; main prints the message and exits 1."""


def to_msg(values: np.ndarray, label: str) -> Float32MultiArray:
    """A float vector as a Float32MultiArray with one labelled dimension."""
    data = np.asarray(values, dtype=np.float32).reshape(-1)
    msg = Float32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=data.size, stride=data.size)]
    msg.data = data.tolist()
    return msg


def from_msg(msg: Float32MultiArray, size: int, what: str) -> np.ndarray:
    """Message -> float vector of `size`; ValueError saying what is wrong (never trust input)."""
    data = np.asarray(msg.data, dtype=np.float64)
    if data.size != size:
        raise ValueError(f'{what}: expected {size} values, got {data.size}')
    if not np.isfinite(data).all():
        raise ValueError(f'{what}: contains NaN or inf')
    return data


def blendshapes_from_msg(msg: Float32MultiArray, what: str) -> np.ndarray:
    """Message -> the 52 blendshapes; ValueError also for values far outside [0, 1] (beyond
    ingest's RANGE_TOLERANCE): anyone on the domain can publish, and such values are garbage,
    not a face (clipping them would make a full expression of them)."""
    data = from_msg(msg, NUM_BLENDSHAPES, what)
    outside = (data < -RANGE_TOLERANCE) | (data > 1.0 + RANGE_TOLERANCE)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(f'{what}: {ARKIT_NAMES[i]} is {data[i]:g}, outside [0, 1] '
                         f'(tolerance {RANGE_TOLERANCE})')
    return data


def describe(text: str, *, lo: float | None = None, hi: float | None = None,
             integer: bool = False, read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor, with a range where the parameter has one."""
    desc = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None and hi is not None:
        if integer:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
    return desc


Apply = Callable[[Any], None]   # takes a new value into effect
Check = Callable[[Any], object]  # raises ValueError, saying why, for a value it refuses


class LiveParameters:
    """A node's parameters that take effect when set at run time (ros2/demos'
    set_parameters_callback pattern): rclpy checks type and range against the descriptor, the
    on-set callback runs each parameter's own check (a refusal carries the reason back to the
    caller and changes nothing), and the post-set callback, once the values are stored,
    applies them. Parameters without an applier are declared read-only by `declare`.
    """

    def __init__(self, node: Node) -> None:
        self._logger = node.get_logger()
        self._apply: dict[str, Apply] = {}
        self._check: dict[str, Check] = {}
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def add(self, name: str, apply: Apply, check: Check | None = None) -> None:
        """Honour parameter `name` when set: `check` may refuse a value, `apply` applies it."""
        self._apply[name] = apply
        if check is not None:
            self._check[name] = check

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            check = self._check.get(parameter.name)
            if check is None:
                continue
            try:
                check(parameter.value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=_reason(parameter.name, exc))
        return SetParametersResult(successful=True)

    def _post_set(self, parameters: list[Parameter]) -> None:
        for parameter in parameters:
            apply = self._apply.get(parameter.name)
            if apply is None:
                continue
            try:
                apply(parameter.value)
            except Exception as exc:  # a bug in an applier must not end the executor
                self._logger.error(f'parameter {parameter.name}: could not apply '
                                   f'{parameter.value!r}: {exc!r}')
            else:
                self._logger.info(f'parameter {parameter.name} set to {parameter.value!r}')


def _reason(name: str, exc: Exception) -> str:
    text = str(exc)
    return text if text.startswith(name) else f'{name}: {text}'


_LIVE: weakref.WeakKeyDictionary[Node, LiveParameters] = weakref.WeakKeyDictionary()


def declare(node: Node, name: str, default: Any, text: str, *, on_set: Apply | None = None,
            check: Check | None = None, **kwargs: Any) -> Any:
    """Declare a parameter with its descriptor and return its value.

    With `on_set` the parameter is writable and `on_set(value)` applies a new value at run time
    (after `check(value)`, if given, accepted it); without, it is read-only. Appliers join
    after the declaration, so declaring never calls them.
    """
    value = node.declare_parameter(
        name, default, describe(text, read_only=on_set is None, **kwargs)).value
    if check is not None:
        try:
            check(value)
        except ValueError as exc:
            raise StartupError(_reason(name, exc)) from None
    if on_set is not None:
        live = _LIVE.get(node)
        if live is None:
            live = _LIVE[node] = LiveParameters(node)
        live.add(name, on_set, check)
    return value


def setter(target: object, attribute: str) -> Apply:
    """An applier that sets `target.attribute` to the new value."""
    def apply(value: Any) -> None:
        setattr(target, attribute, value)
    return apply


class ThrottledWarnings:
    """A node's rate-limited warnings (and errors): one per reason every `period` seconds,
    with a count of the ones held back."""

    def __init__(self, node: Node, period: float = 2.0) -> None:
        self._logger = node.get_logger()
        self._throttle = WarningThrottle(period)

    def warn(self, reason: str, text: str) -> None:
        """A warning, unless one of this reason went out within the period."""
        message = self._throttle.message(reason, text)
        if message is not None:
            self._logger.warning(message)

    def error(self, reason: str, text: str) -> None:
        """An error, unless one of this reason went out within the period."""
        message = self._throttle.message(reason, text)
        if message is not None:
            self._logger.error(message)


NodeT = TypeVar('NodeT', bound=Node)


def create_or_exit(factory: Callable[[], NodeT], name: str) -> NodeT:
    """Build a node; a startup problem (bad parameter, wrong model) is one line and exit 1."""
    try:
        return factory()
    except (StartupError, InvalidParameterValueException, ParameterException, ValueError,
            OSError) as exc:
        print(f'{name}: cannot start: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        raise SystemExit(1) from None
    except KeyboardInterrupt:  # SIGINT while starting (a model still loading): a clean stop
        rclpy.try_shutdown()
        raise SystemExit(0) from None


# How long a spinning node may take to notice a stop signal (a timer wakes spin_once).
STOP_POLL = 0.1


def _wake() -> None:
    """The stop poll's timer: it only has to return, so that the spin loop looks again."""


class _StopSignals:
    """SIGINT and SIGTERM for a node's main(). Before spinning (a model still loading) they
    interrupt as usual; while spinning they only ask the spin loop to end. rclpy's own
    handlers are not installed: they shut the context down from another thread, which races
    the executor (an RCLError building its wait set), and the KeyboardInterrupt they chain to
    can land between two bytecodes of the executor, leaving a half-built Task whose `__del__`
    prints a traceback at exit. Both were seen in CI."""

    def __init__(self) -> None:
        self.spinning = False
        self.requested = threading.Event()

    def install(self) -> None:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: object) -> None:
        if not self.spinning:
            raise KeyboardInterrupt
        self.requested.set()


def run_node(factory: Callable[[], NodeT], name: str, args: list[str] | None = None,
             exit_status: Callable[[NodeT], int] | None = None) -> int:
    """Every node's main(): init, build (or exit 1 saying why), spin until SIGINT, SIGTERM or
    a shutdown of the context (exit 0, no traceback), destroy; `exit_status(node)` overrides
    the 0."""
    stop = _StopSignals()
    stop.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = create_or_exit(factory, name)
    executor = rclpy.get_global_executor()
    try:
        executor.add_node(node)
        # One timer, made once, wakes the executor every STOP_POLL so that a stop is seen.
        # Not spin_once(timeout_sec=...): with a timeout, every call after a callback builds a
        # new wait generator with a new rcl timer, which cost about 1 ms of the end-to-end
        # median and more at p99 (BENCHMARKS.md, measured against each other).
        node.create_timer(STOP_POLL, _wake)
        stop.spinning = True
        while not stop.requested.is_set() and executor.context.ok():
            executor.spin_once()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0 if exit_status is None else exit_status(node)


def safe_commands(msg: Float32MultiArray, robot: RobotDescription, topic: str,
                  warnings: ThrottledWarnings, refusal: str) -> np.ndarray | None:
    """The commands in `msg` if they are the robot's size, finite and safe (every range kept,
    no antagonistic pair with both sides active); else None and a throttled warning that
    starts with `refusal` (what the node does instead) and says why.

    For nodes that act on a command topic anyone on the domain can publish: a face takes, and a
    phone is answered with, only safe commands, never a repaired copy of unsafe ones.
    """
    try:
        commands = from_msg(msg, robot.num_actuators, topic)
    except ValueError as exc:
        warnings.warn('bad_commands', f'{refusal}: {exc}')
        return None
    if robot.violations(commands).any():
        warnings.warn('unsafe_commands', f'{refusal}: {topic} breaks a range or has both sides '
                                         'of an antagonistic pair active (a real face would tear)')
        return None
    return commands
