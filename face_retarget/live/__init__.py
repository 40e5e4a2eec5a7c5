"""The live path without ROS: what the nodes run between a phone and the robot.

- `ingest`: phone frames (tcp_json, Live Link UDP) decoded and validated, with reasons;
- `phone_servers`: the sockets phones send to: the tcp_json server (connection slots, answers
  in order, limits against hostile clients) and the Live Link UDP receiver;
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
from face_retarget.live.phone_servers import (
    ListenError,
    LiveLinkUdpReceiver,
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
    CommandSmoother,
    DriverSettings,
    ExponentialMovingAverage,
    interpolate,
    rate_limit,
)
from face_retarget.live.solving import NewestWorker, WarmStart

__all__ = [
    'CalibrationError', 'ClientFilter', 'CommandSmoother', 'DriverSettings',
    'ExponentialMovingAverage', 'Frame', 'IngestError', 'LineSplitter', 'ListenError',
    'LiveLinkUdpReceiver', 'NeutralTracker', 'NewestWorker', 'PendingAnswer', 'SafeSetpoints',
    'ServerLimits', 'SkinSafetyFilter', 'TcpJsonServer', 'TcpRobotLink', 'UnsafeCommandError',
    'UnsafeInputError', 'WarmStart', 'WarningThrottle', 'calibration_frame_indices',
    'decode_answers', 'decode_json_frame', 'decode_livelink_datagram', 'encode_answer',
    'encode_json_frame', 'integer_ranges', 'interpolate', 'neutral_from_frames', 'rate_limit',
    'take_neutral',
]
