"""blendshape_ingest's shared token as a process: refused at start when unusable (saying why,
never showing it), and from the environment: the phone that sends it is served, a stranger is
answered with an error and closed; the token is never in the log."""

from __future__ import annotations

import json
import re
import socket

import numpy as np
import pytest
from support import NodeProcess, assert_clean_exit

from face_retarget.live.ingest import encode_json_frame
from face_retarget.testing.processes import ros_env

pytestmark = pytest.mark.process

TOKEN = 'lab-phone-7f3a9c2e51'


@pytest.mark.parametrize('params, message, secret', [
    ({'token': 'abc123secret'}, 'the token from the token parameter is 12 bytes, shorter than '
     'the minimum of 16', 'abc123secret'),
    ({'token': 1234567890123456}, 'the token parameter is a int, not a string', '1234567890123456'),
    ({'token_file': '/nonexistent/token'}, 'cannot read token_file /nonexistent/token', None),
    ({'token': TOKEN, 'protocol': 'livelink_udp'}, 'a token is only checked by tcp_json', TOKEN),
])
def test_an_unusable_token_is_refused_at_start(ros_domain, tmp_path, params, message, secret):
    proc = NodeProcess('blendshape_ingest', ros_domain, {'port': 0, **params}, log_dir=tmp_path)
    code, out = proc.wait(60)
    assert_clean_exit('blendshape_ingest', code, out, expected=1)
    assert message in out, out
    assert secret is None or secret not in out.replace(' '.join(proc.cmd), '')


def test_a_token_from_the_environment_admits_the_phone_and_closes_on_a_stranger(ros_domain,
                                                                              tmp_path):
    proc = NodeProcess('blendshape_ingest', ros_domain, {'port': 0, 'answer_wait': 0.0},
                       log_dir=tmp_path, env=ros_env(ros_domain, FACE_RETARGET_TOKEN=TOKEN))
    try:
        out = proc.wait_for_output('listening for tcp_json')
        assert 'token required' in out
        port = int(re.search(r'on [\d.]+:(\d+)', out).group(1))
        answers = {}
        for name, token in (('phone', TOKEN), ('stranger', TOKEN[:-1] + 'x')):
            with socket.create_connection(('127.0.0.1', port), timeout=10) as sock, \
                    sock.makefile('rb') as reader:
                sock.sendall(encode_json_frame(1.0, np.full(52, 0.2), token))
                answers[name] = json.loads(reader.readline())
                if name == 'stranger':
                    answers['stranger then'] = reader.readline()
        assert answers['phone']['ack'] == 1.0 and 'error' not in answers['phone']
        assert 'token missing or wrong' in answers['stranger']['error']
        assert answers['stranger then'] == b''  # closed
        proc.wait_for_output('wrong token in its first frame')
    finally:
        code, log = proc.stop()
    assert_clean_exit('blendshape_ingest', code, log)
    assert TOKEN not in log and TOKEN[:-1] not in log
