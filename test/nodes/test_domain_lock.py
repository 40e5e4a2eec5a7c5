"""Domain ids for tests: held by a lock, and never one that a leaked process is still on."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from face_retarget.testing.processes import DOMAIN_IDS, DomainLock, domains_in_use


@pytest.mark.process
def test_a_domain_a_stray_process_is_on_is_passed_over():
    probe = DomainLock()
    free = probe.domain_id
    probe.release()
    # A stray: a process on that domain whose test released the lock without stopping it.
    stray = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'],
                             env=dict(os.environ, ROS_DOMAIN_ID=str(free)))
    try:
        assert free in domains_in_use()
        lock = DomainLock()
        try:
            assert lock.domain_id != free and lock.domain_id in DOMAIN_IDS
        finally:
            lock.release()
    finally:
        stray.kill()
        stray.wait()
    assert free not in domains_in_use()


def test_domains_in_use_reads_each_processs_environment(tmp_path):
    # a /proc of three processes: one on domain 7, one with none, one with garbage
    for pid, environ in (('11', b'A=1\0ROS_DOMAIN_ID=7\0B=2\0'), ('12', b'PATH=/bin\0'),
                         ('13', b'ROS_DOMAIN_ID=seven\0')):
        (tmp_path / pid).mkdir()
        (tmp_path / pid / 'environ').write_bytes(environ)
    (tmp_path / 'self').mkdir()           # not a process id: not read
    assert domains_in_use(tmp_path) == {7}
