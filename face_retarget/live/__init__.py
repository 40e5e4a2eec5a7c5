"""The live path without ROS: what the nodes run between a phone and the robot.

- `ingest`: phone frames (tcp_json, Live Link UDP) decoded and validated, with reasons;
- `phone_servers`: the tcp_json server phones send to (answers in order, deadlines and limits
  against hostile clients), with `connection_slots` (who holds the `max_clients` slots, whom
  a new client evicts), `tokens` (the optional shared token), `listening` (what the sockets
  share) and `livelink_udp` (the Live Link UDP receiver);
- `calibration`: a user's neutral from 10 frames (paper, III-D) and automatic tracking;
- `solving`: the optimiser's loop: the newest target only, warm starts, surviving a failing solve;
- `smoothing`: the driver's settings, EMA, interpolation to the control rate, rate limits,
  easing to rest;
- `safety`: skin safety for untrusted commands (the last gate before a face);
- `robot_link`: the driver's TCP link to a robot controller (newest frame wins, reconnects).

Plain classes and functions on numpy arrays and sockets, unit-tested without a ROS graph; the
nodes (`face_retarget.nodes`) only adapt ROS messages and parameters to them.
"""

from face_retarget.live.calibration import (
    CalibrationError,
    NeutralTracker,
    calibration_frame_indices,
    neutral_from_frames,
    take_neutral,
)
from face_retarget.live.ingest import (
    ClientFilter,
    Frame,
    IngestError,
    LineSplitter,
    WarningThrottle,
    decode_answers,
    decode_json_frame,
    decode_livelink_datagram,
    encode_answer,
    encode_json_frame,
)
from face_retarget.live.listening import ListenError
from face_retarget.live.livelink_udp import LiveLinkUdpReceiver
from face_retarget.live.phone_servers import (
    PendingAnswer,
    ServerLimits,
    TcpJsonServer,
)
from face_retarget.live.robot_link import TcpRobotLink
from face_retarget.live.safety import (
    SafeSetpoints,
    SkinSafetyFilter,
    UnsafeCommandError,
    UnsafeInputError,
    integer_ranges,
)
from face_retarget.live.smoothing import (
    SMOOTHING_MODES,
    CommandSmoother,
    DriverSettings,
    ExponentialMovingAverage,
    Smoother,
    TimeSmoother,
    interpolate,
    make_smoother,
    rate_limit,
)
from face_retarget.live.solving import NewestWorker

__all__ = [
    'SMOOTHING_MODES', 'CalibrationError', 'ClientFilter', 'CommandSmoother', 'DriverSettings',
    'ExponentialMovingAverage', 'Frame', 'IngestError', 'LineSplitter', 'ListenError',
    'LiveLinkUdpReceiver', 'NeutralTracker', 'NewestWorker', 'PendingAnswer', 'SafeSetpoints',
    'ServerLimits', 'SkinSafetyFilter', 'Smoother', 'TcpJsonServer', 'TcpRobotLink',
    'TimeSmoother', 'UnsafeCommandError', 'UnsafeInputError', 'WarningThrottle',
    'calibration_frame_indices', 'decode_answers', 'decode_json_frame',
    'decode_livelink_datagram', 'encode_answer', 'encode_json_frame', 'integer_ranges',
    'interpolate', 'make_smoother', 'neutral_from_frames', 'rate_limit', 'take_neutral',
]
