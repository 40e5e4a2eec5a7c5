"""A FaceGeometry drawn with matplotlib (Agg): onto an Axes, or into a PNG file.

The same parts, colours and widths as the SVG writer; the y axis is flipped so that the canvas's
downward y reads as in SVG. Stroke widths are canvas units converted to points for the Axes's
size, so a face looks the same at any figure size.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from face_retarget.view.parts import FaceGeometry

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def draw_face(ax: Axes, face: FaceGeometry, title: str = '') -> None:
    """Draw a face onto `ax` (which it sets to the canvas, aspect equal, no ticks)."""
    from matplotlib.patches import Polygon

    ax.set_xlim(0.0, face.width)
    ax.set_ylim(face.height, 0.0)
    ax.set_aspect('equal')
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    fig = ax.get_figure(root=True)
    assert fig is not None
    axes_inches = ax.get_position().width * fig.get_figwidth()
    points_per_unit = 72.0 * axes_inches / face.width
    for z, part in enumerate(p for p in face.parts if p.visible):
        width = part.width * points_per_unit if part.stroke else 0.0
        if part.closed:
            ax.add_patch(Polygon(part.points, closed=True, facecolor=part.fill or 'none',
                                 edgecolor=part.stroke or 'none', linewidth=width,
                                 alpha=part.alpha, joinstyle='round', zorder=z))
        else:
            ax.plot(part.points[:, 0], part.points[:, 1], color=part.stroke or 'black',
                    linewidth=width, alpha=part.alpha, solid_capstyle='round',
                    solid_joinstyle='round', zorder=z)


def write_face_png(path: str | Path, face: FaceGeometry, *, title: str = '',
                   pixel_width: int = 300) -> Path:
    """One face as a PNG file of `pixel_width` pixels across; returns the path."""
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(pixel_width / dpi, pixel_width * face.height / face.width / dpi), dpi=dpi)
    ax = fig.add_axes((0.0, 0.0, 1.0, 0.92 if title else 1.0))
    draw_face(ax, face, title)
    out = Path(path)
    fig.savefig(out, format='png', metadata={'Software': None})
    return out
