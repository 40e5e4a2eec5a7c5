"""Real node processes for the checks: a private ROS domain, start/stop, RSS, an observer.

Domain ids come from face_retarget.process_graph (fcntl locks, the scheme the test suite uses),
so a check never shares a graph with a test run or another check. Discovery stays on loopback.
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time
from contextlib import contextmanager
from pathlib import Path

# One domain-id allocator and environment for tests, bench and checks alike.
from face_retarget.process_graph import VENV_BIN, DomainLock, ros_env


def _param(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list):
        return '[' + ','.join(f"'{v}'" if isinstance(v, str) else str(v) for v in value) + ']'
    return str(value)


class Node:
    """One node executable from this venv as its own process; output to a log file."""

    def __init__(self, executable: str, domain_id: int, params: dict, log_dir: Path,
                 namespace: str = '/face') -> None:
        self.name = executable
        self.cmd = [str(VENV_BIN / executable), '--ros-args', '-r', f'__ns:={namespace}']
        for key, value in params.items():
            self.cmd += ['-p', f'{key}:={_param(value)}']
        self.log_path = log_dir / f'{executable}.{time.time_ns()}.log'
        self._log = open(self.log_path, 'w+')
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=ros_env(domain_id), start_new_session=True)

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, text: str, timeout: float = 30.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            out = self.output()
            if text in out:
                return out
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise RuntimeError(f'{self.name}: {text!r} not in its output:\n{self.output()[-2000:]}')

    def alive(self) -> bool:
        return self.proc.poll() is None

    def rss_kib(self) -> int:
        """Resident set size from /proc (0 once the process is gone)."""
        try:
            for line in Path(f'/proc/{self.proc.pid}/status').read_text().splitlines():
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
        except OSError:
            pass
        return 0

    def stop(self, timeout: float = 15.0) -> int:
        """SIGINT and wait; SIGKILL if it does not stop. Returns the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.flush()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._log.close()


class Observer:
    """An rclpy node in this process on the check's domain, spun by a background thread."""

    def __init__(self, domain_id: int, namespace: str = '/face') -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node as RosNode

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = RosNode('reliability_observer', namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutting down underneath us
                return

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def wait_until(predicate, timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


@contextmanager
def domain():
    lock = DomainLock()
    try:
        yield lock.domain_id
    finally:
        lock.release()
