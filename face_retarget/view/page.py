"""The live page (one self-contained HTML document, no outside scripts) and its frame messages.

The page opens a WebSocket to `/ws` and replaces both faces, the differences and the response
time with each message; it reconnects with a growing delay when the socket closes or is refused.
For tests and scripts the page mirrors the counters on <body> as data-* attributes.
"""

from __future__ import annotations

import json
from html import escape

from face_retarget.view.comparison import Snapshot
from face_retarget.view.geometry import face_geometry
from face_retarget.view.svg import face_svg

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 0; background: #faf7f4; color: #2b2b2b; }
header { padding: 8px 16px; background: #3b2f2a; color: #fff; font-size: 15px; }
header span { opacity: 0.8; margin-left: 12px; }
main { display: flex; flex-wrap: wrap; gap: 16px; padding: 12px 16px; }
figure { margin: 0; width: 280px; }
figcaption { font-size: 13px; margin-bottom: 4px; }
.note { font-size: 12px; color: #555; margin: 4px 0 0 0; }
.face { width: 280px; height: 336px; background: #fff; border: 1px solid #ddd; }
.face svg { width: 100%; height: 100%; }
section { font-size: 13px; width: 330px; }
h3 { font-size: 14px; margin: 6px 0; }
table { border-collapse: collapse; }
td, th { padding: 2px 8px; text-align: right; }
td:first-child, th:first-child { text-align: left; }
"""

_SCRIPT = """
const body = document.body;
const maxClients = Number(body.dataset.maxClients);
let delay = 500;
function show(id, text) { document.getElementById(id).textContent = text; }
function render(m) {
  if (m.person_svg) document.querySelector('#person .face').innerHTML = m.person_svg;
  if (m.robot_svg) document.querySelector('#robot .face').innerHTML = m.robot_svg;
  show('robot-note', m.robot_note);
  show('response', m.response);
  const rows = m.differences.map(d => '<tr><td>' + d[0] + '</td><td>' + d[1].toFixed(2) +
    '</td><td>' + d[2].toFixed(2) + '</td></tr>').join('');
  document.querySelector('#differences tbody').innerHTML = rows;
  const c = m.counts;
  show('counts', 'frames: target ' + c.target + ' (' + c.refused_target + ' refused), observed ' +
       c.observed + ' (' + c.refused_observed + ' refused)');
  body.dataset.version = m.version;
  body.dataset.targetFrames = c.target; body.dataset.observedFrames = c.observed;
  body.dataset.refusedTarget = c.refused_target; body.dataset.refusedObserved = c.refused_observed;
  body.dataset.robotCalibrated = m.robot_calibrated;
}
function connect() {
  const socket = new WebSocket((location.protocol === 'https:' ? 'wss://' : 'ws://') +
                               location.host + '/ws');
  socket.onopen = () => { delay = 500; body.dataset.connected = 'true'; show('status', 'live'); };
  socket.onmessage = e => render(JSON.parse(e.data));
  socket.onclose = () => {
    body.dataset.connected = 'false';
    show('status', 'not connected (refused or closed: face_view serves at most ' + maxClients +
         ' browsers at once); retrying in ' + (delay / 1000).toFixed(1) + ' s');
    setTimeout(connect, delay);
    delay = Math.min(10000, delay * 2);
  };
}
connect();
"""


def page_html(*, max_clients: int, title: str = 'face_retarget: live faces') -> str:
    """The self-contained page: its script draws the SVG the socket sends."""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title>
<style>{_STYLE}</style></head>
<body data-max-clients="{max_clients}" data-version="0" data-connected="false">
<header>{escape(title)}<span id="status">connecting</span></header>
<main>
<figure id="person"><figcaption>person: <code>blendshapes/target</code></figcaption>
<div class="face"></div><p class="note">calibrated with the person's neutral</p></figure>
<figure id="robot"><figcaption>robot: <code>blendshapes/observed</code></figcaption>
<div class="face"></div><p class="note" id="robot-note">waiting</p></figure>
<section><h3>response time</h3><p id="response">waiting</p>
<h3>largest differences</h3>
<table id="differences"><thead><tr><th>shape</th><th>person</th><th>robot</th></tr></thead>
<tbody></tbody></table><p id="counts"></p></section>
</main>
<script>{_SCRIPT}</script>
</body></html>
"""


def frame_message(snapshot: Snapshot) -> str:
    """One WebSocket message (JSON) for a snapshot: both faces as SVG, the numbers as text."""
    person = face_svg(face_geometry(snapshot.person), title='person') if snapshot.person is not None else ''
    robot = face_svg(face_geometry(snapshot.robot), title='robot') if snapshot.robot is not None else ''
    if snapshot.response is not None:
        response = (f'{1000 * snapshot.response.lag:.0f} ms: the lag that best aligns the robot\'s '
                    f'calibrated reading with the target over the last {snapshot.response.window:g} s '
                    f'(mean difference {snapshot.response.error:.3f} per shape at that lag)')
    else:
        response = f'not measured: {snapshot.response_note}'
    note = ('calibrated with the robot default (' if snapshot.robot_calibrated
            else 'raw reading; robot default ') + snapshot.default_source + (
                ')' if snapshot.robot_calibrated else '')
    return json.dumps({
        'version': snapshot.version, 'person_svg': person, 'robot_svg': robot,
        'robot_calibrated': snapshot.robot_calibrated, 'robot_note': note,
        'differences': [[n, round(p, 3), round(r, 3)] for n, p, r in snapshot.differences],
        'response': response, 'counts': snapshot.counts,
    })
