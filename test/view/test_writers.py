"""SVG and PNG writers: both draw the one geometry, deterministically."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from matplotlib.image import imread

from face_retarget.face.arkit import NUM_BLENDSHAPES, blendshape_index
from face_retarget.view import EYES_REGION, MOUTH_REGION, face_geometry, face_svg, write_face_png

SVG_NS = '{http://www.w3.org/2000/svg}'


def vector(**values: float) -> np.ndarray:
    out = np.zeros(NUM_BLENDSHAPES)
    for name, value in values.items():
        out[blendshape_index(name)] = value
    return out


def test_svg_has_one_element_per_visible_part_in_order() -> None:
    face = face_geometry(vector(jawOpen=0.6, mouthDimpleLeft=0.5))
    root = ET.fromstring(face_svg(face, title='person'))
    drawn = [el.get('class', '').removeprefix('part-') for el in root
             if el.tag in (SVG_NS + 'polygon', SVG_NS + 'polyline')]
    assert drawn == [p.name for p in face.parts if p.visible]
    assert 'tongue' not in drawn and 'dimple_left' in drawn and 'dimple_right' not in drawn
    assert root.get('viewBox') == '0 0 200 240'
    lip = root.find(f"{SVG_NS}polygon[@class='part-upper_lip']")
    assert lip is not None
    first = [float(v) for v in lip.get('points', '').split()[0].split(',')]
    assert np.allclose(first, face.part('upper_lip').points[0], atol=0.01)


def test_svg_is_deterministic_and_sized_on_request() -> None:
    v = np.random.default_rng(1).random(NUM_BLENDSHAPES)
    assert face_svg(face_geometry(v)) == face_svg(face_geometry(v))
    assert re.search(r'width="300" height="360"', face_svg(face_geometry(v), pixel_width=300))


def test_png_draws_the_same_face(tmp_path: Path) -> None:
    closed = write_face_png(tmp_path / 'closed.png', face_geometry(vector()), pixel_width=200)
    opened = write_face_png(tmp_path / 'open.png', face_geometry(vector(jawOpen=1.0)), pixel_width=200)
    again = write_face_png(tmp_path / 'again.png', face_geometry(vector(jawOpen=1.0)), pixel_width=200)
    assert opened.read_bytes() == again.read_bytes()
    a, b = imread(closed), imread(opened)
    assert a.shape[:2] == (240, 200)              # one pixel per canvas unit at this width
    x0, y0, x1, y1 = (int(v) for v in MOUTH_REGION)
    mouth_change = np.abs(a[y0:y1, x0:x1, :3] - b[y0:y1, x0:x1, :3]).mean()
    ex0, ey0, ex1, ey1 = (int(v) for v in EYES_REGION)
    rest_change = np.abs(a[ey0:ey1, ex0:ex1, :3] - b[ey0:ey1, ex0:ex1, :3]).mean()
    assert mouth_change > 0.05 and rest_change == 0.0
    # The open mouth's inside is drawn in the mouth colour (#4d1b1e) near the lips' centre.
    face = face_geometry(vector(jawOpen=1.0))
    cx = round(face.anchors['upper_lip_centre'][0])
    cy = round(0.5 * (face.anchors['upper_lip_centre'][1] + face.anchors['lower_lip_centre'][1]))
    assert np.allclose(b[cy, cx, :3], [0x4d / 255, 0x1b / 255, 0x1e / 255], atol=0.02)
