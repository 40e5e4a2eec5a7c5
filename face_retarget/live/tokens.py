"""The shared token that lets a phone drive the face over tcp_json, without ROS.

Optional: with a token configured, the first frame of every connection must carry it
(``"token": "..."``); a connection without it, or with another one, is answered with an error
and closed, and nothing it sent is published. The token is compared in constant time
(`hmac.compare_digest`), never logged, never echoed. It can come from a parameter, a file or
an environment variable (the last two keep it off the command line and the process list);
one that is empty or shorter than MIN_TOKEN_BYTES is refused at start.
"""

from __future__ import annotations

import hmac
import os
from collections.abc import Mapping
from pathlib import Path

MIN_TOKEN_BYTES = 16
TOKEN_ENV = 'FACE_RETARGET_TOKEN'
TOKEN_REFUSED = 'token missing or wrong: the first frame must carry this node\'s "token"'


class TokenError(ValueError):
    """A token that cannot be used (empty, too short, unreadable, given twice); says why."""


def checked_token(token: str, source: str) -> bytes:
    """The token as bytes; TokenError if it is empty or under MIN_TOKEN_BYTES (naming `source`,
    never the token)."""
    raw = token.encode('utf-8')
    if not raw:
        raise TokenError(f'the token from {source} is empty')
    if len(raw) < MIN_TOKEN_BYTES:
        raise TokenError(f'the token from {source} is {len(raw)} bytes, shorter than the '
                         f'minimum of {MIN_TOKEN_BYTES}')
    return raw


def load_token(value: str = '', file: str = '',
               environ: Mapping[str, str] | None = None) -> bytes | None:
    """The configured token, from at most one of: `value`, the file `file` (one line; its
    trailing newline is not part of it) and the environment variable TOKEN_ENV. None when none
    is given; TokenError when it is unusable or more than one is given."""
    environ = os.environ if environ is None else environ
    given = {name: text for name, text in (
        ('the token parameter', value or None),
        (f'token_file {file}', _read_file(file) if file else None),
        (f'the environment variable {TOKEN_ENV}', environ.get(TOKEN_ENV)),
    ) if text is not None}
    if len(given) > 1:
        raise TokenError('a token is given more than once (' + ', '.join(given) + '): give one')
    if not given:
        return None
    (source, token), = given.items()
    return checked_token(token, source)


def _read_file(file: str) -> str:
    try:
        return Path(file).read_text(encoding='utf-8').rstrip('\r\n')
    except (OSError, UnicodeDecodeError) as exc:
        raise TokenError(f'cannot read token_file {file}: {getattr(exc, "strerror", None) or exc}'
                         ) from None


def token_matches(expected: bytes, given: object) -> bool:
    """Whether a frame's "token" is the expected one, in time independent of where they differ."""
    if not isinstance(given, str):
        return False
    return hmac.compare_digest(expected, given.encode('utf-8', errors='surrogatepass'))
