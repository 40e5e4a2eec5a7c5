"""The optional shared token of tcp_json: where it comes from, what is refused at start, and
the server refusing connections without it (answered, closed, nothing published, never
logged) on real loopback sockets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support.sockets import LineClient

from face_retarget.live.ingest import encode_json_frame
from face_retarget.live.phone_servers import ServerLimits, TcpJsonServer
from face_retarget.live.tokens import (
    MIN_TOKEN_BYTES,
    TOKEN_ENV,
    TOKEN_REFUSED,
    TokenError,
    load_token,
    token_matches,
)

TOKEN = 'correct horse battery staple'
OTHER = 'correct horse battery stapler'


def test_a_token_comes_from_the_parameter_a_file_or_the_environment(tmp_path):
    assert load_token(environ={}) is None
    assert load_token(TOKEN, environ={}) == TOKEN.encode()
    file = tmp_path / 'token'
    file.write_text(TOKEN + '\n')
    assert load_token(file=str(file), environ={}) == TOKEN.encode()  # its newline is not part
    assert load_token(environ={TOKEN_ENV: TOKEN}) == TOKEN.encode()


@pytest.mark.parametrize('token, message', [
    ('', 'is empty'),
    ('x' * (MIN_TOKEN_BYTES - 1), f'15 bytes, shorter than the minimum of {MIN_TOKEN_BYTES}'),
])
def test_an_empty_or_short_token_is_refused_saying_so_and_not_showing_it(tmp_path, token, message):
    file = tmp_path / 'token'
    file.write_text(token)
    for kwargs in ({'file': str(file), 'environ': {}}, {'environ': {TOKEN_ENV: token}}):
        with pytest.raises(TokenError, match=message) as refused:
            load_token(**kwargs)
        assert token == '' or token not in str(refused.value)


def test_a_token_given_twice_or_an_unreadable_file_is_refused(tmp_path):
    with pytest.raises(TokenError, match='given more than once'):
        load_token(TOKEN, environ={TOKEN_ENV: TOKEN})
    with pytest.raises(TokenError, match=r'cannot read token_file .*nothing'):
        load_token(file=str(tmp_path / 'nothing'), environ={})


def test_tokens_match_only_exactly():
    assert token_matches(TOKEN.encode(), TOKEN)
    for given in (OTHER, TOKEN[:-1], '', None, 17, ['x'], TOKEN.upper()):
        assert not token_matches(TOKEN.encode(), given)


class Ingest:
    def __init__(self, token: str | None) -> None:
        self.published: list[np.ndarray] = []
        self.warnings: list[tuple[str, str]] = []
        self.server = TcpJsonServer(
            '127.0.0.1', 0, lambda b: self.published.append(b) is None,
            lambda r, t: self.warnings.append((r, t)), limits=ServerLimits(answer_wait=0.0),
            token=None if token is None else token.encode())

    def reasons(self) -> list[str]:
        return [r for r, _ in self.warnings]


@pytest.fixture
def ingest():
    made: list[Ingest] = []

    def make(token: str | None) -> Ingest:
        made.append(Ingest(token))
        return made[-1]

    yield make
    for i in made:
        i.server.close()


def _frame(t: float, token: str | None = None) -> bytes:
    return encode_json_frame(t, np.full(52, 0.3), token)


def test_with_a_token_only_a_phone_that_sends_it_first_is_served(ingest):
    node = ingest(TOKEN)
    phone = LineClient(node.server.port)
    phone.send(_frame(1.0, TOKEN) + _frame(2.0))  # the first frame carries it, then no more
    assert [a['ack'] for a in phone.answers(2)] == [1.0, 2.0]
    for first in (_frame(3.0), _frame(3.0, OTHER), b'not json\n', b'x' * 20000 + b'\n'):
        stranger = LineClient(node.server.port)
        stranger.send(first + _frame(4.0) + _frame(5.0, TOKEN))
        sent_back = stranger.closed_by_server()
        # One answer, the refusal (an oversized line is refused as such, then the next line
        # must carry the token): nothing published, a token after that is never read.
        answers = [json.loads(line) for line in sent_back.splitlines()]
        assert answers[-1]['error'] == TOKEN_REFUSED and answers[-1]['commands'] is None
        assert len(answers) == (2 if len(first) > 20000 else 1)
    assert len(node.published) == 2
    assert node.reasons().count('bad_token') == 4
    log = ' '.join(text for _, text in node.warnings)
    assert TOKEN not in log and 'correct horse' not in log
    assert 'no token in its first frame' in log and 'wrong token in its first frame' in log


def test_a_token_sent_to_a_node_without_one_is_served_with_a_warning(ingest):
    node = ingest(None)
    phone = LineClient(node.server.port)
    phone.send(_frame(1.0, TOKEN))
    assert phone.answer()['ack'] == 1.0 and len(node.published) == 1
    assert node.reasons() == ['token_not_required']
    assert 'none configured: serving it' in node.warnings[0][1]
    assert TOKEN not in node.warnings[0][1]
