"""A FaceGeometry as an SVG document: one element per visible part, in drawing order."""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from face_retarget.view.parts import FaceGeometry, Part


def _points(part: Part) -> str:
    return ' '.join(f'{x:.2f},{y:.2f}' for x, y in part.points.tolist())


def _element(part: Part) -> str:
    tag = 'polygon' if part.closed else 'polyline'
    attrs = [f'class={quoteattr("part-" + part.name)}', f'points="{_points(part)}"',
             f'fill="{part.fill or "none"}"']
    if part.stroke:
        attrs += [f'stroke="{part.stroke}"', f'stroke-width="{part.width:g}"',
                  'stroke-linecap="round"', 'stroke-linejoin="round"']
    if part.alpha < 1.0:
        attrs.append(f'opacity="{part.alpha:.3f}"')
    return f'<{tag} {" ".join(attrs)}/>'


def face_svg(face: FaceGeometry, *, title: str = '', pixel_width: int | None = None) -> str:
    """The SVG text of a face; `pixel_width` fixes its size (default: it fills its container)."""
    size = ''
    if pixel_width is not None:
        height = round(pixel_width * face.height / face.width)
        size = f' width="{pixel_width}" height="{height}"'
    body = '\n'.join(_element(p) for p in face.parts if p.visible)
    label = f'<title>{title}</title>\n' if title else ''
    return (f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {face.width:g} {face.height:g}"'
            f'{size} role="img">\n{label}{body}\n</svg>\n')
