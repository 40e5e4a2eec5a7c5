"""The package's nodes as separate processes on a private DDS domain (no ROS imported here).

There is no `ros2 launch` on a PyPI install, and tests, benchmarks and fault-injection checks all
need the same thing: start real node processes (the console scripts), give the graph its own
domain id so that nothing else on the machine sees it, stop every node with SIGINT and check
that it exited cleanly. Domain ids are allocated with an fcntl lock on
/tmp/face_retarget_domain_<id>.lock, so parallel pytest workers and other checkouts of this
project on the same machine never share a domain. A free lock is not enough: a node that an
earlier test leaked (its test failed before stopping it) stays on its domain after the lock is
gone, and the next test there meets two graphs. So a domain that a live process still names
in its environment is passed over. Discovery stays on loopback.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from face_retarget.testing.waiting import wait_until

VENV_BIN = Path(sys.executable).parent

# Domain ids usable with the default port mapping are 0..232; stay clear of the default 0 and
# of low ids people pick by hand.
DOMAIN_IDS = range(101, 233)

# A node to start: (executable, parameters) or (executable, parameters, namespace).
NodeSpec = tuple[str, Mapping[str, object]] | tuple[str, Mapping[str, object], str]


class DomainLock:
    """A ROS domain id this process holds (an fcntl lock) until `release()`."""

    def __init__(self) -> None:
        self.fh: IO[str] | None = None
        self.domain_id = -1
        in_use = domains_in_use()   # once: a scan of every process's environment
        for candidate in DOMAIN_IDS:
            # held open for as long as the lock is: not a with-block
            fh = open(f'/tmp/face_retarget_domain_{candidate}.lock', 'a')  # noqa: SIM115
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.close()
                continue
            if candidate in in_use:   # locked by nobody, yet a stray is on it
                fcntl.flock(fh, fcntl.LOCK_UN)
                fh.close()
                continue
            self.fh, self.domain_id = fh, candidate
            return
        raise RuntimeError(f'no free ROS domain id in {DOMAIN_IDS}')

    def release(self) -> None:
        """Give the domain id back."""
        if self.fh is not None:
            fcntl.flock(self.fh, fcntl.LOCK_UN)
            self.fh.close()
            self.fh = None


def domains_in_use(proc: Path = Path('/proc')) -> set[int]:
    """The ROS_DOMAIN_ID of every live process that sets one (other users' processes, and
    systems without /proc, are not seen)."""
    found: set[int] = set()
    for entry in proc.glob('[0-9]*'):
        try:
            environ = (entry / 'environ').read_bytes()
        except OSError:
            continue   # gone, or not ours to read
        for item in environ.split(b'\0'):
            if item.startswith(b'ROS_DOMAIN_ID='):
                value = item[len(b'ROS_DOMAIN_ID='):]
                if value.isdigit():
                    found.add(int(value))
                break
    return found


def ros_param_value(value: object) -> str:
    """A Python value as a `--ros-args -p name:=value` literal."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list):
        return '[' + ','.join(f"'{v}'" if isinstance(v, str) else str(v) for v in value) + ']'
    return str(value)


def ros_env(domain_id: int, **extra: str) -> dict[str, str]:
    """This process's environment for a node on `domain_id`: loopback discovery, unbuffered."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.update(extra)
    return env


class NodeProcess:
    """A node started as its own process (console script), stopped with SIGINT.

    The one process wrapper for tests, the bench and the reliability checks; output goes to a
    log file in `log_dir`, which stays readable after the process ends.
    """

    def __init__(self, executable: str | Path, domain_id: int,
                 params: Mapping[str, object] | None = None, namespace: str = '/face',
                 log_dir: Path | None = None, env: Mapping[str, str] | None = None,
                 args: Sequence[str] | None = None,
                 extra_ros_args: Sequence[str] | None = None) -> None:
        self.name = Path(executable).name
        cmd = [str(executable if Path(executable).is_absolute() else VENV_BIN / executable)]
        # Parameter files first: a later -p overrides them.
        cmd += [*list(args or []), '--ros-args', '-r', f'__ns:={namespace}', *list(extra_ros_args or [])]
        for key, value in (params or {}).items():
            cmd += ['-p', f'{key}:={ros_param_value(value)}']
        self.cmd = cmd
        self.log_path = (log_dir or Path('/tmp')) / f'{self.name}.{os.getpid()}.{time.time_ns()}.log'
        self.log = open(self.log_path, 'w+')  # noqa: SIM115  # open while the process runs
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                     env=dict(env or ros_env(domain_id)), start_new_session=True)

    def output(self) -> str:
        """Everything it has printed so far (stdout and stderr)."""
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, text: str, timeout: float = 20.0) -> str:
        """The output once it contains `text`; RuntimeError if it does not in time or exits."""
        wait_until(lambda: text in self.output() or not self.alive(), timeout, step=0.05)
        out = self.output()  # read again: it may have printed `text` just before exiting
        if text in out:
            return out
        raise RuntimeError(f'{self.name}: {text!r} not in its output:\n{out[-4000:]}')

    def wait(self, timeout: float) -> tuple[int, str]:
        """Until it exits by itself (a node refusing to start, a collector done); returns
        (exit status, output). Killed (-9) if it is still running after `timeout`."""
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        out = self.output()
        self.log.close()
        return self.proc.returncode, out

    def alive(self) -> bool:
        """Whether the process is still running."""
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

    def stop(self, timeout: float = 15.0, signum: int = signal.SIGINT) -> tuple[int, str]:
        """SIGINT (or `signum`), wait; returns (exit status, output). Killed (-9) if it does
        not stop."""
        if self.proc.poll() is None:
            self.proc.send_signal(signum)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        out = self.output()
        self.log.close()
        return self.proc.returncode, out

    def kill(self) -> None:
        """SIGKILL at once (a crash, as the reliability checks need it); idempotent."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


def has_traceback(output: str) -> bool:
    """Whether a process printed a Python traceback: never part of a clean exit."""
    return 'Traceback' in output


def exit_problems(name: str, code: int | None, output: str, expected: int = 0) -> list[str]:
    """What is wrong with how a process ended: an exit status other than `expected` (0: a
    clean stop; 1: a node refusing to start), a Python traceback in its output. [] if none."""
    problems = []
    if code != expected:
        problems.append(f'{name} exited {code}' + (f', not {expected}' if expected else ''))
    if has_traceback(output):
        problems.append(f'{name} printed a traceback')
    return problems


def assert_clean_exit(name: str, code: int | None, output: str, expected: int = 0) -> None:
    """AssertionError with the output if `exit_problems` finds anything."""
    # Raised explicitly (not `assert`): benchmarks and checks rely on it under python -O too.
    problems = exit_problems(name, code, output, expected)
    if problems:
        raise AssertionError('; '.join(problems) + f':\n{output}')


@contextmanager
def node_processes(domain_id: int, specs: Sequence[NodeSpec],
                   log_dir: Path) -> Iterator[dict[str, NodeProcess]]:
    """Start nodes from (executable, params[, namespace]); on exit SIGINT all, check clean exits."""
    procs = [NodeProcess(spec[0], domain_id, spec[1], log_dir=log_dir,
                         namespace=spec[2] if len(spec) == 3 else '/face') for spec in specs]
    try:
        yield {p.name: p for p in procs}
    except BaseException:
        for p in procs:
            p.kill()
        raise
    results = [(p.name, *p.stop()) for p in procs]
    for name, code, out in results:
        assert_clean_exit(name, code, out)


@contextmanager
def ros_domain() -> Iterator[int]:
    """A ROS domain id held by this process for the duration."""
    lock = DomainLock()
    try:
        yield lock.domain_id
    finally:
        lock.release()
