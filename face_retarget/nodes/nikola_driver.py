"""`nikola_driver`: commands/safe -> the face, at the control rate; publishes commands/applied.

Each new command is validated and made safe by `live.safety` on its own (defence in depth:
the driver trusts no upstream filter), smoothed in time (`live.smoothing`: the newest command
held and filtered with time constants in seconds, so 5, 20 or 60 Hz input is followed alike;
mode `paper` is the paper's per-message EMA and 4 steps at 20 Hz), and every tick's setpoint is
made safe and checked again (an average of two safe commands can have both sides of a pair
active, a lead overshoots); the integers sent to
the controller are checked once more after rounding. commands/direct sets a setpoint exactly, with
no smoothing: data collection must apply the sampled command itself. Watchdog: with no command
for `watchdog_timeout` seconds, the face eases to rest at `rest_speed` units per second.
The defaults are `live.smoothing.DriverSettings`; the smoothing, the rate, the watchdog and
`reconnect_max` take effect when set at run time, `robot`, `backend`, `host` and `port` are
read-only.

Backends: `sim` (nothing beyond commands/applied, which the `virtual_face` node watches) and
`tcp`, the robot controller through `live.robot_link.TcpRobotLink` (frame format
`face_retarget.nikola/1`, described there and in docs/NODES.md).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.face.robot import RobotDescriptionError, load_robot
from face_retarget.live.robot_link import RECONNECT_MAX, TcpRobotLink
from face_retarget.live.safety import (
    SafeSetpoints,
    UnsafeCommandError,
    UnsafeInputError,
    integer_ranges,
)
from face_retarget.live.smoothing import SMOOTHING_MODES, DriverSettings
from face_retarget.nodes.common import (
    ACTUATORS,
    COMMAND_QOS,
    StartupError,
    ThrottledWarnings,
    declare,
    run_node,
    to_msg,
)

BACKENDS = ('sim', 'tcp')


def _check_mode(value: Any) -> None:
    """Refuse a smoothing mode the driver does not know."""
    if value not in SMOOTHING_MODES:
        raise ValueError(f'{value!r} is not one of {SMOOTHING_MODES}')


class NikolaDriverNode(Node):
    """commands/safe (smoothed) and commands/direct (exact) -> the face, at the control rate."""

    def __init__(self) -> None:
        super().__init__('nikola_driver')
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)")
        backend = declare(self, 'backend', 'sim', f'where commands go: one of {BACKENDS}')
        host = declare(self, 'host', '127.0.0.1', 'tcp backend: robot controller address')
        port = declare(self, 'port', 7000, 'tcp backend: robot controller port', lo=1, hi=65535,
                       integer=True)
        reconnect_max = declare(self, 'reconnect_max', RECONNECT_MAX,
                                'tcp backend: longest backoff, s', lo=0.1, hi=60.0,
                                on_set=self._set_reconnect_max)
        defaults = DriverSettings()
        self.settings = DriverSettings(
            control_rate=declare(self, 'control_rate', defaults.control_rate,
                                 'setpoints per second (the paper: 20)', lo=1.0, hi=1000.0,
                                 on_set=self._setting('control_rate')),
            smoothing=declare(self, 'smoothing', defaults.smoothing,
                              f'one of {SMOOTHING_MODES} (docs/NODES.md)',
                              on_set=self._setting('smoothing'), check=_check_mode),
            time_constant=declare(self, 'time_constant', defaults.time_constant,
                                  'smoothing time constant per stage, s (not paper)',
                                  lo=0.001, hi=10.0, on_set=self._setting('time_constant')),
            lead=declare(self, 'lead', defaults.lead,
                         'feed-forward of the actuators\' time constant, s (0: none)',
                         lo=0.0, hi=1.0, on_set=self._setting('lead')),
            one_euro_beta=declare(self, 'one_euro_beta', defaults.one_euro_beta,
                                  'one_euro: cut-off rise per range/s of command speed',
                                  lo=0.0, hi=1000.0, on_set=self._setting('one_euro_beta')),
            ema_alpha=declare(self, 'ema_alpha', defaults.ema_alpha,
                              'paper: EMA weight of a new command (1: no smoothing)',
                              lo=0.01, hi=1.0, on_set=self._setting('ema_alpha')),
            interpolation_steps=declare(self, 'interpolation_steps', defaults.interpolation_steps,
                                        'paper: ticks from one command to the next',
                                        lo=1, hi=100, integer=True,
                                        on_set=self._setting('interpolation_steps')),
            watchdog_timeout=declare(self, 'watchdog_timeout', defaults.watchdog_timeout,
                                     'seconds without a command before easing to rest',
                                     lo=0.05, hi=3600.0, on_set=self._setting('watchdog_timeout')),
            rest_speed=declare(self, 'rest_speed', defaults.rest_speed,
                               'easing to rest: actuator units per second', lo=0.1, hi=100000.0,
                               on_set=self._setting('rest_speed')),
        )
        if backend not in BACKENDS:
            raise StartupError(f'backend {backend!r} is not one of {BACKENDS}')
        try:
            self.robot = load_robot(robot_path or None)
        except RobotDescriptionError as exc:
            raise StartupError(str(exc)) from None
        if backend == 'tcp' and not integer_ranges(self.robot):
            raise StartupError('backend tcp sends integer commands: every actuator min and max '
                               f'in {self.robot.source} must be an integer')
        self.setpoints = SafeSetpoints(self.robot, self.settings)
        self.warnings = ThrottledWarnings(self)
        self._last_command: float | None = None  # monotonic time of the last accepted command
        self._resting_logged = True
        self.link: TcpRobotLink | None = None
        if backend == 'tcp':
            self.link = TcpRobotLink(host, port, self.robot, reconnect_max=reconnect_max,
                                     log=self._link_log)
        self.publisher = self.create_publisher(Float32MultiArray, 'commands/applied', COMMAND_QOS)
        self.create_subscription(Float32MultiArray, 'commands/safe', self._on_safe, COMMAND_QOS)
        self.create_subscription(Float32MultiArray, 'commands/direct', self._on_direct, COMMAND_QOS)
        self._last_tick = time.monotonic()
        self._timer = self.create_timer(1.0 / self.settings.control_rate, self._tick)

    # ---- parameters set at run time -----------------------------------------------------
    def _setting(self, name: str) -> Callable[[Any], None]:
        def apply(value: Any) -> None:
            self.settings = replace(self.settings, **{name: value})
            self.setpoints.configure(self.settings)   # appliers run only after __init__
            if name == 'control_rate':
                self._timer.timer_period_ns = round(1e9 / self.settings.control_rate)
                self._timer.reset()
        return apply

    def _set_reconnect_max(self, value: float) -> None:
        if self.link is not None:
            self.link.reconnect_max = value

    # ---- commands in, setpoints out -----------------------------------------------------
    def _link_log(self, level: str, text: str) -> None:
        if level == 'info':
            self.get_logger().info(text)
        else:
            self.warnings.warn('link', text)

    def _accept(self, msg: Float32MultiArray, topic: str,
                apply: Callable[[object, str], None]) -> None:
        try:
            apply(msg.data, topic)
        except UnsafeInputError as exc:
            self.warnings.warn('bad_commands', f'dropped commands: {exc}')
            return
        self._last_command = time.monotonic()
        self._resting_logged = False

    def _on_safe(self, msg: Float32MultiArray) -> None:
        now = time.monotonic()
        self._accept(msg, 'commands/safe',
                     lambda data, what: self.setpoints.push(data, now, what))

    def _on_direct(self, msg: Float32MultiArray) -> None:
        self._accept(msg, 'commands/direct', self.setpoints.hold)

    def _tick(self) -> None:
        settings = self.settings
        now = time.monotonic()
        # Easing moves rest_speed units per second of real time, so a late tick (a loaded
        # machine) moves further instead of stretching the time to rest.
        elapsed = min(now - self._last_tick, settings.watchdog_timeout)
        self._last_tick = now
        idle = (self._last_command is None
                or now - self._last_command > settings.watchdog_timeout)
        try:
            if idle and self._last_command is not None:
                applied = self.setpoints.ease_to_rest(
                    max(settings.rest_step, settings.rest_speed * elapsed))
                if self.setpoints.at_rest and not self._resting_logged:
                    self.get_logger().info('watchdog: no commands, face at rest')
                    self._resting_logged = True
            else:
                applied = self.setpoints.tick(now)
            if self.link is not None:
                self.link.send(applied)
        except UnsafeCommandError as exc:  # a bug upstream of the wire: send nothing this tick
            self.get_logger().error(str(exc))
            return
        self.publisher.publish(to_msg(applied, ACTUATORS))

    def destroy_node(self) -> None:
        """Close the robot link, then stop."""
        if self.link is not None:
            self.link.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """The `nikola_driver` executable: run the node until SIGINT."""
    return run_node(NikolaDriverNode, 'nikola_driver', args)


if __name__ == '__main__':
    sys.exit(main())
