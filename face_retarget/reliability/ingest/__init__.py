"""Reliability checks of `blendshape_ingest` at the socket level.

- `fuzz`: malformed input of both protocols against a real node (`inputs` generates it,
  `attacks` sends it), the `ingest_fuzz` check;
- `slow_loris`: half-open and silent connections holding every slot while a phone connects,
  the `ingest_slow_loris` check.
"""

__all__: list[str] = []
