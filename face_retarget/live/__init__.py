"""The live path without ROS: what the nodes run between a phone and the robot.

- `ingest`: phone frames (tcp_json, Live Link UDP) decoded and validated, with reasons;
- `calibration`: a user's neutral from 10 frames (paper, III-D) and automatic tracking;
- `smoothing`: EMA, interpolation to the control rate, rate limits, easing to rest;
- `safety`: skin safety for untrusted commands (the last gate before a face).

Plain classes and functions on numpy arrays, unit-tested without a ROS graph.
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
from face_retarget.live.safety import (
    SafeSetpoints,
    SkinSafetyFilter,
    UnsafeCommandError,
    UnsafeInputError,
    integer_ranges,
)
from face_retarget.live.smoothing import CommandSmoother, ExponentialMovingAverage, interpolate, rate_limit

__all__ = [
    'CalibrationError', 'ClientFilter', 'CommandSmoother', 'ExponentialMovingAverage', 'Frame',
    'IngestError', 'LineSplitter', 'NeutralTracker', 'SafeSetpoints', 'SkinSafetyFilter',
    'UnsafeCommandError', 'UnsafeInputError', 'WarningThrottle', 'calibration_frame_indices',
    'decode_answers', 'decode_json_frame', 'decode_livelink_datagram', 'encode_answer',
    'encode_json_frame', 'integer_ranges', 'interpolate', 'neutral_from_frames', 'rate_limit',
    'take_neutral',
]
