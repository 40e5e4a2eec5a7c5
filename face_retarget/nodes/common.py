"""What every node shares: QoS per stream, Float32MultiArray conversion, parameter helpers."""

from __future__ import annotations

import sys

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from std_msgs.msg import Float32MultiArray, MultiArrayDimension

from face_retarget.live.ingest import WarningThrottle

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


def declare(node: Node, name: str, default, text: str, **kwargs):
    """Declare a parameter with its descriptor and return its value."""
    return node.declare_parameter(name, default, describe(text, **kwargs)).value


class ThrottledWarnings:
    """A node's rate-limited warnings: one per reason every `period` seconds, with a count."""

    def __init__(self, node: Node, period: float = 2.0) -> None:
        self._logger = node.get_logger()
        self._throttle = WarningThrottle(period)

    def warn(self, reason: str, text: str) -> None:
        message = self._throttle.message(reason, text)
        if message is not None:
            self._logger.warning(message)


def create_or_exit(factory, name: str):
    """Build a node; a startup problem (bad parameter, wrong model) is one line and exit 1."""
    import rclpy
    from rclpy.exceptions import InvalidParameterValueException, ParameterException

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
