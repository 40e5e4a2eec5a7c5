"""Commands stopping: the driver's watchdog must bring the face to rest, from its farthest safe
command, within the documented bound (driver defaults)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from face_retarget.face.robot import RobotDescription, load_robot
from face_retarget.live.smoothing import TIMER_SLACK, DriverSettings
from face_retarget.reliability import CheckResult, register
from face_retarget.testing.observer import GraphObserver, wait_for_subscribers
from face_retarget.testing.processes import NodeProcess, exit_problems, ros_domain
from face_retarget.testing.waiting import Pacer

APPLIED = 'commands/applied'


def watchdog_bound(robot: RobotDescription, command: np.ndarray,
                   driver: DriverSettings) -> float:
    """Documented worst case (`DriverSettings.time_to_rest`) from `command` to rest."""
    return driver.time_to_rest(float(np.abs(np.asarray(command) - robot.rest).max()))


@register('watchdog_rest')
def check_watchdog_rest(quick: bool, workdir: Path) -> CheckResult:
    """Stop commands with the face far from rest; it must reach rest within the bound."""
    trials = 1 if quick else 5
    robot = load_robot()
    defaults = DriverSettings()
    rate, timeout, rest_speed = defaults.control_rate, defaults.watchdog_timeout, defaults.rest_speed
    # The farthest safe command from rest: every actuator at max, then the skin rule.
    far = robot.make_safe(robot.upper)
    bound = watchdog_bound(robot, far, defaults)
    times: list[float] = []
    notes: list[str] = []

    def at_rest(values: np.ndarray) -> bool:
        return bool(np.array_equal(values, robot.rest))

    with ros_domain() as domain_id:
        driver = NodeProcess('nikola_driver', domain_id, {}, log_dir=workdir)
        observer = GraphObserver(domain_id, 'reliability_observer', background=True)
        try:
            from std_msgs.msg import Float32MultiArray

            from face_retarget.nodes.common import COMMAND_QOS, to_msg

            applied = observer.recorder(command=[APPLIED])
            direct = observer.node.create_publisher(Float32MultiArray, 'commands/direct',
                                                    COMMAND_QOS)
            if not (applied.wait_for(APPLIED, 4, timeout=30) and wait_for_subscribers(direct, 30)):
                raise RuntimeError('driver not up: ' + driver.output()[-500:])
            for k in range(trials):
                # Hold the face far from rest for a while (commands at 20 Hz: pacing a sender),
                # then stop sending.
                pacer = Pacer(20.0)
                for _ in range(10):
                    pacer.wait()
                    direct.publish(to_msg(far, 'actuators'))
                last = time.monotonic()  # the moment of the last command
                def rested(since: float = last) -> bool:
                    return any(at_rest(m.values) for m in applied.since(APPLIED, since))

                if not applied.wait_until(rested, bound + 5):
                    notes.append(f'trial {k}: not at rest within {bound + 5:.1f} s')
                    continue
                reached = next(m.at for m in applied.since(APPLIED, last) if at_rest(m.values))
                times.append(reached - last)
        finally:
            observer.close()
            code, log = driver.stop()
    commands = applied.values(APPLIED)
    if len(commands) and robot.violations(commands).any():
        notes.append('unsafe command while easing to rest')
    notes += exit_problems('nikola_driver', code, log)
    late = [t for t in times if t > bound]
    return CheckResult(
        name='watchdog_rest',
        what=f'commands stopped {trials} times with the face at its farthest safe command from '
             'rest (driver defaults)',
        survived=len(times) == trials and not late and not notes,
        lost='nothing',
        rerun='face-retarget reliability --only watchdog_rest',
        details=[
            f'driver defaults: control_rate {rate:g} Hz, watchdog_timeout {timeout:g} s, '
            f'rest_speed {rest_speed:g} units/s; largest distance to rest '
            f'{np.abs(far - robot.rest).max():g} units',
            f'documented bound: watchdog_timeout + distance / rest_speed + max(3 ticks, '
            f'{TIMER_SLACK:g} s) = {bound:.3f} s',
            f'measured, last command to the face at rest: '
            f'{", ".join(f"{t:.2f}" for t in times)} s (max {max(times, default=0):.2f} s)',
            'every commands/applied message while easing to rest was safe',
            *notes,
        ],
    )
