"""`calibration`: blendshapes/raw -> blendshapes/target (raw minus the user's neutral).

Service `calibrate` (std_srvs/Trigger) samples the newest raw frame every 0.1 s, 10 times
(the paper, III-D), and refuses with a reason when no frame has arrived, frames stop coming,
or the face moved. The service is a coroutine that awaits one-shot timers, so the node runs
on the single-threaded executor and the 60 Hz subscription is never held up by it (rclpy's
multi-threaded executor dropped about a third of a 60 Hz stream on two cores).
The neutral is published latched on calibration/neutral. With `auto_neutral`,
`live.calibration.NeutralTracker` follows the neutral without a button. Every parameter takes
effect when set at run time (a calibration under way finishes with the values it began with).
Targets are published only once a neutral exists: uncalibrated targets would be wrong.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Float32MultiArray
from std_srvs.srv import Trigger

from face_retarget.face.arkit import calibrate
from face_retarget.live.calibration import (
    CALIBRATION_FRAMES,
    CALIBRATION_INTERVAL,
    MAX_NEUTRAL_VARIANCE,
    CalibrationError,
    NeutralTracker,
    neutral_from_frames,
)
from face_retarget.nodes.common import (
    BLENDSHAPES,
    LATCHED_QOS,
    SENSOR_QOS,
    ThrottledWarnings,
    blendshapes_from_msg,
    declare,
    run_node,
    setter,
    to_msg,
)


class CalibrationNode(Node):
    """blendshapes/raw minus the user neutral -> blendshapes/target; the calibrate service."""

    def __init__(self) -> None:
        super().__init__('calibration')
        self.frames = declare(self, 'frames', CALIBRATION_FRAMES, 'frames per calibration',
                              lo=2, hi=100, integer=True, on_set=self._set_frames)
        self.interval = declare(self, 'interval', CALIBRATION_INTERVAL,
                                'seconds between calibration frames', lo=0.0, hi=1.0,
                                on_set=self._set_interval)
        self.max_variance = declare(self, 'max_variance', MAX_NEUTRAL_VARIANCE,
                                    'largest per-blendshape variance of a still face', lo=0.0, hi=1.0,
                                    on_set=self._set_max_variance)
        self.frame_timeout = declare(self, 'frame_timeout', 0.5,
                                     'seconds without a frame that count as frames stopping',
                                     lo=0.01, hi=10.0, on_set=setter(self, 'frame_timeout'))
        self.auto_neutral = declare(self, 'auto_neutral', False,
                                    'track the neutral automatically (no button needed)',
                                    on_set=self._set_auto_neutral)
        self.tracker = NeutralTracker(self.frames, self.interval, self.max_variance)
        self.warnings = ThrottledWarnings(self)
        self._latest: tuple[float, np.ndarray] | None = None  # (arrival monotonic, raw)
        self.neutral: np.ndarray | None = None
        self.target_pub = self.create_publisher(Float32MultiArray, 'blendshapes/target', SENSOR_QOS)
        self.neutral_pub = self.create_publisher(Float32MultiArray, 'calibration/neutral', LATCHED_QOS)
        # A coroutine callback holds its group until it returns (about 1 s here), so the
        # subscription and the service's wake-up timers each need a group of their own.
        self._timer_group = ReentrantCallbackGroup()
        self.create_subscription(Float32MultiArray, 'blendshapes/raw', self._on_raw, SENSOR_QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(Trigger, 'calibrate', self._on_calibrate,
                            callback_group=MutuallyExclusiveCallbackGroup())

    # ---- parameters set at run time (a calibration under way keeps the values it began with)
    def _set_frames(self, frames: int) -> None:
        self.frames = self.tracker.window = frames

    def _set_interval(self, interval: float) -> None:
        self.interval = self.tracker.interval = interval

    def _set_max_variance(self, max_variance: float) -> None:
        self.max_variance = self.tracker.max_variance = max_variance

    def _set_auto_neutral(self, on: bool) -> None:
        if on and self.neutral is not None:
            self.tracker.neutral = self.neutral.copy()  # tracking starts from the current neutral
        self.auto_neutral = on

    # ---- frames and the service ---------------------------------------------------------
    def _on_raw(self, msg: Float32MultiArray) -> None:
        try:
            raw = blendshapes_from_msg(msg, 'blendshapes/raw')
        except ValueError as exc:
            self.warnings.warn('bad_raw', f'dropped frame: {exc}')
            return
        now = time.monotonic()
        self._latest = (now, raw)
        if self.auto_neutral and self.tracker.update(now, raw) and self.tracker.neutral is not None:
            self._set_neutral(self.tracker.neutral, announce=False)
        neutral = self.neutral
        if neutral is None:
            self.warnings.warn('uncalibrated', 'no neutral yet: call the calibrate service '
                               '(or set auto_neutral); targets are not published until then')
            return
        self.target_pub.publish(to_msg(calibrate(raw, neutral), BLENDSHAPES))

    def _set_neutral(self, neutral: np.ndarray, announce: bool = True) -> None:
        self.neutral = np.asarray(neutral, dtype=np.float64)
        self.neutral_pub.publish(to_msg(self.neutral, BLENDSHAPES))
        if announce:
            self.get_logger().info(f'neutral set (mean {self.neutral.mean():.3f})')

    async def _on_calibrate(self, request: Trigger.Request,
                            response: Trigger.Response) -> Trigger.Response:
        frames, interval, max_variance = self.frames, self.interval, self.max_variance
        try:
            neutral = neutral_from_frames(await self._sample_frames(frames, interval), max_variance)
        except CalibrationError as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().warning(f'calibration refused: {exc}')
            return response
        self._set_neutral(neutral)
        if self.auto_neutral:
            self.tracker.neutral = neutral.copy()  # tracking continues from the user's neutral
        response.success = True
        response.message = f'neutral from {frames} frames over {(frames - 1) * interval:.1f} s'
        return response

    async def _sample_frames(self, count: int, interval: float) -> np.ndarray:
        """The newest frame at each of `count` instants `interval` apart."""
        if self._latest is None:
            raise CalibrationError('no blendshape frames received yet on blendshapes/raw: '
                                   'is the phone streaming?')
        start = time.monotonic()
        frames = []
        for k in range(count):
            await self._sleep(start + k * interval - time.monotonic())
            arrived, raw = self._latest
            age = time.monotonic() - arrived
            if age > self.frame_timeout:
                raise CalibrationError(
                    f'frames stopped coming: none for {age:.2f} s (frame {k + 1} of {count})')
            frames.append(raw)
        return np.stack(frames)

    async def _sleep(self, seconds: float) -> None:
        """Yield to the executor for `seconds` without blocking it (a one-shot timer)."""
        if seconds <= 0.0:
            return
        woken = Future()

        def wake() -> None:
            timer.cancel()
            woken.set_result(None)

        timer = self.create_timer(seconds, wake, callback_group=self._timer_group)
        try:
            await woken
        finally:
            self.destroy_timer(timer)


def main(args: list[str] | None = None) -> int:
    """The `calibration` executable: run the node until SIGINT."""
    return run_node(CalibrationNode, 'calibration', args)


if __name__ == '__main__':
    sys.exit(main())
