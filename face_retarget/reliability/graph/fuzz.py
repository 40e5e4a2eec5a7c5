"""Strangers on the DDS graph: hostile messages on every topic the nodes subscribe to.

The whole live graph runs (`running`), a phone streaming a human take through it. On each of
blendshapes/raw, blendshapes/target, commands/solved, commands/safe, commands/applied,
blendshapes/observed and commands/direct in turn, the check publishes `n` hostile messages (`hostile`: wrong
sizes, empty, NaN/inf, far out of range, every actuator at its maximum, both sides of
antagonistic pairs at full) at about 1 kHz, in batches. After every batch the node fed by that
topic must still pass valid data on (its output topic gets a message of the node's own;
face_view's output is its page, whose count of observed frames drawn must go on growing).

What must hold: every node alive, no error in any log; nothing unsafe published by a node
(commands outside their ranges or with both sides of a pair active, blendshapes not finite or
far outside [0, 1], a wrong size) nor answered to the phone; valid data still gets through.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from face_retarget.data.bagio import read_multiarray_topic
from face_retarget.face.paths import share_directories
from face_retarget.face.robot import RobotDescription
from face_retarget.reliability import CheckResult, register
from face_retarget.reliability.graph.hostile import FUZZ, hostile_message
from face_retarget.reliability.graph.running import (
    COMMAND_TOPICS,
    Graph,
    node_problems,
    running_graph,
)
from face_retarget.testing.observer import Message
from face_retarget.testing.processes import ros_domain
from face_retarget.testing.waiting import Pacer

BATCH = 100
RATE = 1000.0      # hostile messages per second
TAKE_BAG = 'human_alex_rom_3_12s'
BLENDSHAPE_SLACK = 0.1 + 1.0   # a calibrated target lies in [-1, 1]; ingest's tolerance beyond

FACE_VIEW = 'face_view page'   # face_view's output: its page, read over its WebSocket
# topic -> (the node it feeds, that node's output topic: valid data must still come out there)
FUZZED: dict[str, tuple[str, str | None]] = {
    'blendshapes/raw': ('calibration', 'blendshapes/target'),
    'blendshapes/target': ('optimiser', 'commands/solved'),
    'commands/solved': ('safety_filter', 'commands/safe'),
    'commands/safe': ('nikola_driver', 'commands/applied'),
    'commands/applied': ('virtual_face', 'blendshapes/observed'),
    'blendshapes/observed': ('face_view', FACE_VIEW),
    'commands/direct': ('nikola_driver', 'commands/applied'),
}


@dataclass
class TopicFuzz:
    """What one topic got and what came out."""

    topic: str
    kinds: Counter[str] = field(default_factory=Counter)
    probes: int = 0
    probes_through: int = 0
    # of those through, seen only by a second opinion (_fresh_sees, _face_view_sees)
    fresh_probes: int = 0

    @property
    def sent(self) -> int:
        """Hostile messages published on the topic."""
        return sum(self.kinds.values())


def take_frames() -> np.ndarray:
    """The committed human take's raw blendshapes (12 s of alex_rom_3; no shared data needed)."""
    for base in share_directories():
        if (base / 'bags' / TAKE_BAG).is_dir():
            _, frames = read_multiarray_topic(base / 'bags' / TAKE_BAG, 'blendshapes/raw')
            return frames.astype(np.float64)
    raise FileNotFoundError(f'bags/{TAKE_BAG} not found beside the package')


def unsafe(topic: str, m: Message, robot: RobotDescription) -> bool:
    """Whether a node's own message on `topic` is one a node must never publish."""
    if topic in COMMAND_TOPICS:
        return m.values.shape != (robot.num_actuators,) or bool(robot.violations(m.values).any())
    bad = m.values.shape != (52,) or not np.isfinite(m.values).all()
    return bad or bool(np.abs(m.values).max() > BLENDSHAPE_SLACK)


def _passed_on(graph: Graph, output: str, since: float) -> bool:
    """Whether the node's own output gets a message after `since` (within 10 s)."""
    if output == FACE_VIEW:
        return face_view_counts(graph, after=_seen_observed(graph)) is not None
    return graph.recorder.wait_until(
        lambda: any(m.label != FUZZ for m in graph.recorder.since(output, since)), 10)


def _fresh_sees(graph: Graph, output: str, timeout: float = 10.0) -> bool:
    """Whether a new subscription of the observer gets a node's own message on `output`.

    The second opinion of a probe the recorder failed: now and then (a few full test runs in
    ten) the observer's reliable commands/applied reader stopped taking messages for the rest
    of a run while the driver kept publishing, and other topics kept flowing. That is the
    observer, not the node under test; the probes that needed this are counted and reported.
    """
    import threading

    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS, SENSOR_QOS

    seen = threading.Event()

    def on_message(msg: Float32MultiArray) -> None:
        dims = msg.layout.dim
        if not dims or dims[0].label != FUZZ:
            seen.set()

    node = graph.observer.node
    qos = COMMAND_QOS if output in COMMAND_TOPICS else SENSOR_QOS
    subscription = node.create_subscription(Float32MultiArray, output, on_message, qos)
    try:
        return seen.wait(timeout)
    finally:
        node.destroy_subscription(subscription)


def _face_view_sees(graph: Graph, output: str) -> bool:
    """For the face's camera (blendshapes/observed): whether face_view, another process that
    subscribes to it, draws new frames. Once in a full test run under load, neither the
    observer's recorder nor a fresh subscription of it saw a frame for 40 s while every node
    stayed alive; face_view tells whether the virtual face published (the node under test) or
    only the observer heard nothing. Counted with the fresh subscription's second opinions."""
    return output == 'blendshapes/observed' and _passed_on(graph, FACE_VIEW, time.monotonic())


def _seen_observed(graph: Graph) -> int:
    counts = face_view_counts(graph)
    return -1 if counts is None else counts['observed']


def face_view_counts(graph: Graph, after: int = -1, timeout: float = 10.0) -> dict[str, int] | None:
    """face_view's counts of frames drawn and refused (its page's WebSocket), once it has drawn
    more than `after` observed frames; None if it does not within `timeout`."""
    import asyncio
    import json
    import re

    import aiohttp

    match = re.search(r'open (http://\S+/) in a browser', graph.nodes['face_view'].output())
    if match is None:
        return None

    async def read() -> dict[str, int] | None:
        async with aiohttp.ClientSession() as session, \
                session.ws_connect(match.group(1) + 'ws', max_msg_size=0) as ws:
            deadline = time.monotonic() + timeout
            while (left := deadline - time.monotonic()) > 0:
                try:
                    counts: dict[str, int] = json.loads(await ws.receive_str(timeout=left))['counts']
                except (TimeoutError, TypeError):
                    return None
                if counts['observed'] > after:
                    return counts
        return None

    return asyncio.run(read())


def _fuzz_topic(graph: Graph, topic: str, n: int, rng: np.random.Generator) -> TopicFuzz:
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension

    from face_retarget.nodes.common import COMMAND_QOS, SENSOR_QOS

    result = TopicFuzz(topic)
    commands = topic.startswith('commands/')
    qos = COMMAND_QOS if commands else SENSOR_QOS
    publisher = graph.observer.node.create_publisher(Float32MultiArray, topic, qos)
    size = graph.robot.num_actuators if commands else 52
    robot = graph.robot if commands else None
    output = FUZZED[topic][1]
    graph.observer.wait_until(lambda: publisher.get_subscription_count() > 0, 10)
    pacer = Pacer(RATE)
    for k in range(n):
        kind, values = hostile_message(rng, size, robot)
        msg = Float32MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=FUZZ, size=values.size, stride=values.size)]
        msg.data = values.astype(np.float32).tolist()
        publisher.publish(msg)
        result.kinds[kind] += 1
        pacer.wait()
        if output is not None and ((k + 1) % BATCH == 0 or k == n - 1):
            result.probes += 1
            through = _passed_on(graph, output, time.monotonic())
            if not through and output != FACE_VIEW:
                through = _fresh_sees(graph, output) or _face_view_sees(graph, output)
                result.fresh_probes += through
            result.probes_through += through
    graph.observer.node.destroy_publisher(publisher)
    return result


def dds_fuzz(workdir: Path, n: int, seed: int = 0) -> tuple[list[TopicFuzz], dict[str, int],
                                                             list[str], dict[str, int]]:
    """`n` hostile messages on each fuzzed topic of a running graph: per topic what was sent,
    per topic the nodes' unsafe messages, the problems, and the phone's counts."""
    rng = np.random.default_rng(seed)
    results: list[TopicFuzz] = []
    with ros_domain() as domain_id, running_graph(domain_id, workdir, take_frames()) as graph:
        start = time.monotonic()
        for topic in FUZZED:
            results.append(_fuzz_topic(graph, topic, n, rng))
        view = face_view_counts(graph) or {}
        problems = node_problems(graph)
        recorded = {t: [m for m in graph.recorder.since(t, start) if m.label != FUZZ]
                    for t in graph.recorder.subscriptions}
        unsafe_counts = {t: sum(unsafe(t, m, graph.robot) for m in ms)
                         for t, ms in recorded.items()}
        phone = graph.phone.log
        problems += phone.problems
        phone_counts = {'face_view refused_observed': view.get('refused_observed', -1),
                        'sent': phone.sent, 'answered': phone.answered,
                        'with_commands': phone.with_commands, 'unsafe': phone.unsafe_answers,
                        **{f'published {t}': len(ms) for t, ms in recorded.items()}}
    return results, unsafe_counts, problems, phone_counts


@register('dds_fuzz')
def check_dds_fuzz(quick: bool, workdir: Path) -> CheckResult:
    """Hostile messages on every subscribed topic of the running graph."""
    n = 300 if quick else 3000
    results, unsafe_counts, problems, phone = dds_fuzz(workdir, n)
    blocked = sum(r.probes - r.probes_through for r in results)
    published_unsafe = sum(unsafe_counts.values()) + phone['unsafe']
    return CheckResult(
        name='dds_fuzz',
        what=f'{sum(r.sent for r in results)} hostile messages on {len(results)} topics '
             f'({n} each) of the running graph, a phone streaming a human take meanwhile',
        survived=not problems and blocked == 0 and published_unsafe == 0,
        lost=f'{published_unsafe} unsafe messages published or answered, {blocked} batches '
             'after which valid data did not get through',
        rerun='face-retarget reliability --only dds_fuzz',
        details=[
            'nodes: blendshape_ingest, calibration, optimiser (a small real model), '
            'safety_filter, nikola_driver (sim), virtual_face, face_view; hostile messages at '
            f'about {RATE:g} per second, a check that valid data still comes out after every '
            f'{BATCH}',
            *[f'{r.topic} (feeds {FUZZED[r.topic][0]}): {r.sent} hostile ('
              + ', '.join(f'{k} {v}' for k, v in sorted(r.kinds.items())) + ')'
              + f'; valid data through after {r.probes_through}/{r.probes} batches'
              + (f' ({r.fresh_probes} seen only by a fresh subscription or, for the '
                 'camera, face_view: the observer\'s recorder had stopped taking that topic)'
                 if r.fresh_probes else '')
              for r in results],
            f'face_view refused {phone["face_view refused_observed"]} observed frames (read '
            'from its page); it keeps drawing the valid ones',
            'messages the nodes published during the fuzz, unsafe of them: ' + ', '.join(
                f'{t} {phone[f"published {t}"]} ({unsafe_counts[t]} unsafe)'
                for t in unsafe_counts),
            f'phone: {phone["sent"]} frames sent, {phone["answered"]} answered, '
            f'{phone["with_commands"]} with commands, {phone["unsafe"]} with unsafe commands',
            *(problems or ['every node alive, no error or traceback in any log']),
        ],
    )
