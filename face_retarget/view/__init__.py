"""Faces to look at: blendshape vectors drawn as a 2D face, for reports and the browser.

- `parts`: what a drawn face is (named parts, each a path of points on a fixed canvas);
- `geometry`: a (52,) ARKit vector -> that face, deterministic, every shape group covered,
  left and right separate;
- `svg`, `png`: the two writers of the same geometry (the browser's SVG, the reports' PNG
  through matplotlib).

numpy only (matplotlib when a PNG is drawn): no torch, no ROS. Imports face/ only.
"""

from face_retarget.view.geometry import checked_face_vector, face_geometry
from face_retarget.view.parts import (
    CANVAS_HEIGHT,
    CANVAS_WIDTH,
    EYES_REGION,
    MOUTH_REGION,
    FaceGeometry,
    Part,
)
from face_retarget.view.png import draw_face, write_face_png
from face_retarget.view.svg import face_svg

__all__ = [
    'CANVAS_HEIGHT', 'CANVAS_WIDTH', 'EYES_REGION', 'MOUTH_REGION', 'FaceGeometry', 'Part',
    'checked_face_vector', 'draw_face', 'face_geometry', 'face_svg', 'write_face_png',
]
