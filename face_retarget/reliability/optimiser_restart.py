"""A crashed solver: the optimiser SIGKILLed and started again while targets stream at 20 Hz.
commands/safe must flow again by itself, with nothing else restarted and every command safe."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from face_retarget.face.robot import load_robot
from face_retarget.reliability import CheckResult, register
from face_retarget.testing.observer import GraphObserver
from face_retarget.testing.processes import NodeProcess, exit_problems, ros_domain
from face_retarget.testing.waiting import Pacer

SAFE = 'commands/safe'


def model_file(path: Path) -> Path:
    """A small real model file (untrained weights suffice: this is about the link)."""
    import torch

    from face_retarget.face.sim import make_virtual_face
    from face_retarget.method.model import ModelBundle, SurrogateMLP, save_model

    robot = load_robot()
    torch.manual_seed(0)
    default = make_virtual_face(robot, seed=0).expected(robot.rest[None])[0]
    save_model(path, ModelBundle(SurrogateMLP(robot.num_actuators, hidden=32, depth=2).eval(),
                                 robot, np.asarray(default)))
    return path


@register('optimiser_restart')
def check_optimiser_restart(quick: bool, workdir: Path) -> CheckResult:
    """SIGKILL the optimiser while targets stream, start it again; it must answer again."""
    restarts = 1 if quick else 3
    robot = load_robot()
    model = model_file(workdir / 'model.pt')
    params = {'model': str(model), 'steps': 20, 'warm_threshold': 0.0, 'torch_threads': 1}
    recover: list[float] = []
    notes: list[str] = []
    with ros_domain() as domain_id:
        safety = NodeProcess('safety_filter', domain_id, {}, log_dir=workdir)
        optimiser = NodeProcess('optimiser', domain_id, params, log_dir=workdir)
        observer = GraphObserver(domain_id, 'reliability_observer', background=True)
        try:
            from std_msgs.msg import Float32MultiArray

            from face_retarget.nodes.common import SENSOR_QOS, to_msg

            out = observer.recorder(command=[SAFE])
            target = observer.node.create_publisher(Float32MultiArray, 'blendshapes/target',
                                                    SENSOR_QOS)
            stop = threading.Event()
            rng = np.random.default_rng(3)

            def feed() -> None:  # targets at 20 Hz, as the calibration node sends them
                pacer = Pacer(20.0)
                while not stop.is_set():
                    target.publish(to_msg(rng.uniform(0, 0.5, 52), 'blendshapes'))
                    pacer.wait()

            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            if not out.wait_for(SAFE, 6, timeout=60):
                raise RuntimeError('no commands/safe before any fault: ' + optimiser.output()[-500:])
            for k in range(restarts):
                optimiser.kill()
                # The fault: the optimiser stays down half a second. Recovery is counted from
                # the new process's start, long after anything the old one sent has arrived.
                time.sleep(0.5)
                started = time.monotonic()
                optimiser = NodeProcess('optimiser', domain_id, params, log_dir=workdir)
                def answering(since: float = started) -> bool:
                    return len(out.since(SAFE, since)) > 3

                if out.wait_until(answering, 60):
                    recover.append(time.monotonic() - started)
                else:
                    notes.append(f'restart {k}: no commands/safe within 60 s')
            stop.set()
            feeder.join()
            if not safety.alive():
                notes.append('safety_filter died')
        finally:
            observer.close()
            stopped = [('safety_filter', *safety.stop()), ('optimiser', *optimiser.stop())]
    commands = out.values(SAFE)
    if len(commands) and robot.violations(commands).any():
        notes.append('unsafe commands/safe')
    for name, code, log in stopped:
        notes += exit_problems(name, code, log)
    return CheckResult(
        name='optimiser_restart',
        what=f'optimiser SIGKILLed and started again {restarts} times while targets stream at 20 Hz',
        survived=len(recover) == restarts and not notes,
        lost='targets arriving while the optimiser was down (by design: only the newest matters)',
        rerun='face-retarget reliability --only optimiser_restart',
        details=[
            'graph: safety_filter + optimiser (20 Adam steps, 1 torch thread), each its own '
            'process; nothing else restarted, no parameter changed',
            f'commands/safe flowing again after each restart: {len(recover)}/{restarts}; time from '
            f'starting the new optimiser process: {", ".join(f"{t:.1f}" for t in recover)} s '
            '(mostly importing torch and loading the model)',
            f'{len(commands)} commands/safe messages, all safe',
            *notes,
        ],
    )
