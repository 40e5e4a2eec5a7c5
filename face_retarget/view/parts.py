"""What a drawn face is made of: named parts, each one path of points on a fixed canvas.

Both writers (SVG for the browser, PNG through matplotlib for the reports) draw these parts and
nothing else, so a face looks the same wherever it is shown. Circles and curves are already
sampled into points here: a writer only joins points with straight segments.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Points = npt.NDArray[np.float64]

# The canvas, in drawing units: x to the right, y downward (SVG's convention; the PNG writer
# flips its axis). The person's left side is drawn on the right, as in a photograph.
CANVAS_WIDTH = 200.0
CANVAS_HEIGHT = 240.0

# Regions of the canvas (x0, y0, x1, y1) that tests and viewers can crop: the lips, the mouth
# opening and the chin at their widest (smile + stretch + mouthLeft, jaw open and forward), and
# the eyes and brows. Nothing the jaw or mouth shapes move reaches the eyes region.
MOUTH_REGION = (46.0, 150.0, 154.0, 236.0)
EYES_REGION = (40.0, 52.0, 160.0, 116.0)


@dataclass(frozen=True)
class Part:
    """One drawn element: a closed polygon (filled) or an open polyline (stroked)."""

    name: str
    points: Points               # (N, 2) canvas coordinates
    closed: bool
    fill: str | None = None      # '#rrggbb' or None
    stroke: str | None = None
    width: float = 1.0           # stroke width in canvas units
    alpha: float = 1.0           # 0: invisible

    @property
    def visible(self) -> bool:
        """Whether the part is drawn at all (a closed eye hides its pupil)."""
        return self.alpha > 0.0 and self.points.shape[0] >= 2

    def looks_like(self, other: Part, tolerance: float = 1e-9) -> bool:
        """Whether two parts draw the same: invisible parts all look alike."""
        if not self.visible and not other.visible:
            return True
        return (self.visible == other.visible and self.points.shape == other.points.shape
                and abs(self.alpha - other.alpha) <= tolerance
                and bool(np.allclose(self.points, other.points, atol=tolerance, rtol=0.0))
                and (self.fill, self.stroke, self.width) == (other.fill, other.stroke, other.width))


@dataclass(frozen=True)
class FaceGeometry:
    """A whole face: parts in drawing order (later parts on top) and named anchor points."""

    parts: tuple[Part, ...]
    anchors: dict[str, tuple[float, float]] = field(default_factory=dict)
    width: float = CANVAS_WIDTH
    height: float = CANVAS_HEIGHT

    def __iter__(self) -> Iterator[Part]:
        return iter(self.parts)

    def part(self, name: str) -> Part:
        """The part called `name`."""
        for part in self.parts:
            if part.name == name:
                return part
        raise KeyError(f'no part named {name!r}; parts: {", ".join(self.names())}')

    def names(self) -> tuple[str, ...]:
        """Names of the parts, in drawing order."""
        return tuple(p.name for p in self.parts)

    def changed_parts(self, other: FaceGeometry, tolerance: float = 1e-9) -> set[str]:
        """Names of the parts that draw differently in `other` (same part list expected)."""
        if self.names() != other.names():
            raise ValueError('faces with different part lists cannot be compared part by part')
        return {a.name for a, b in zip(self.parts, other.parts) if not a.looks_like(b, tolerance)}
