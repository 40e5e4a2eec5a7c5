"""`collector`: the paper's automatic data collection (III-A) through the ROS graph.

Sample commands, send them to the driver (commands/direct), read blendshapes/observed once the
face has come to rest (`settle: auto`, judged on the live camera stream against its noise at
rest; `predict` as soon as its approach to rest can be extrapolated; `fixed` waits
`settle_time`, as the paper does; `observe` the ROS face's own settled read), record the pair:
this is `data.collection.collect` with the ROS-backed face (`RosFaceBackend`), written into a
crash-safe split bag with rosbags. Started again on an unfinished bag it resumes where the last
checkpoint left off (same robot and seed), drawing exactly the samples an uninterrupted run
would have. `strategy: active` (with `prior`, the Live Link takes of the faces it will be asked
for) collects in rounds chosen by a surrogate, as `face-retarget collect --strategy active`
does (`face_retarget.sampling`). When done it exits (or keeps idling with `exit_when_done:
false`; that one parameter may be changed at run time, the others are read-only). When the disk
fills it stops collecting, says so naming the bag and the space, and stays up idle; started
again once there is space, it resumes.
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import rclpy
from rclpy.node import Node

from face_retarget.data.bagio import BagError, BagSpaceError, bag_custom_data
from face_retarget.data.collection import COLLECT_SETTLE_MODES, CollectionResult, collect
from face_retarget.data.settle import DEFAULT_SETTLE, SettleError
from face_retarget.face.backend import FaceBackendError
from face_retarget.face.robot import RobotDescriptionError, load_robot
from face_retarget.nodes.common import StartupError, declare, run_node, setter
from face_retarget.nodes.ros_face import RosFaceBackend
from face_retarget.sampling import STRATEGIES, ActiveSettings, make_sampler


class CollectorNode(Node):
    """Runs the automatic collection over the graph into a bag, in a worker thread."""

    def __init__(self) -> None:
        super().__init__('collector')
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)")
        out = declare(self, 'out', '', 'collection bag folder (resumed if it exists)')
        self.samples = declare(self, 'samples', 20000, 'samples to collect', lo=1, hi=10_000_000,
                               integer=True)
        self.seed = declare(self, 'seed', 0, 'sampling seed', lo=0, hi=2**31 - 1, integer=True)
        settle = declare(self, 'settle_time', -1.0,
                         'fixed wait, and the cap of auto, in seconds (negative: the robot '
                         'description)', lo=-1.0, hi=60.0)
        self.settle = declare(self, 'settle', DEFAULT_SETTLE,
                              'auto (the camera says when the face is at rest), predict (as soon '
                              'as its approach to rest can be extrapolated), fixed or observe')
        if self.settle not in COLLECT_SETTLE_MODES:
            raise StartupError(f'settle {self.settle!r} is not one of '
                               f'{", ".join(COLLECT_SETTLE_MODES)}')
        self.checkpoint_every = declare(self, 'checkpoint_every', 100, 'samples per durable checkpoint',
                                        lo=1, hi=100000, integer=True)
        self.exit_when_done = declare(self, 'exit_when_done', True, 'shut down when the bag is complete',
                                      on_set=setter(self, 'exit_when_done'))
        d = ActiveSettings()
        strategy = declare(self, 'strategy', 'random',
                           'random (the paper) or active (rounds chosen by a surrogate)')
        prior = declare(self, 'prior', '', 'active: Live Link Face takes, comma-separated')
        settings = ActiveSettings(
            first_round=declare(self, 'first_round', d.first_round,
                                'active: random samples before the first surrogate',
                                lo=30, hi=10_000_000, integer=True),
            round_size=declare(self, 'round_size', d.round_size, 'active: samples per round',
                               lo=1, hi=10_000_000, integer=True),
            random_share=declare(self, 'random_share', d.random_share,
                                 'active: share of a round drawn at random', lo=0.0, hi=1.0),
            prior_share=declare(self, 'prior_share', d.prior_share,
                                "active: share solved for the prior's faces", lo=0.0, hi=1.0),
            disagreement_share=declare(self, 'disagreement_share', d.disagreement_share,
                                       'active: share where a committee of surrogates disagrees '
                                       'most', lo=0.0, hi=1.0),
            committee=declare(self, 'committee', d.committee, 'active: members of that committee',
                              lo=2, hi=64, integer=True),
            pool=declare(self, 'pool', d.pool,
                         'active: random candidates the committee weighs per command',
                         lo=1, hi=1000, integer=True),
            noise=declare(self, 'noise', d.noise, 'active: exploration noise (normalised units)',
                          lo=0.0, hi=2.0),
            epochs=declare(self, 'round_epochs', d.epochs, 'active: epochs per warm-started round',
                           lo=1, hi=10000, integer=True),
            threads=declare(self, 'round_threads', d.threads, 'active: torch threads of a round',
                            lo=1, hi=256, integer=True))
        if strategy not in STRATEGIES:
            raise StartupError(f'strategy {strategy!r} is not one of {", ".join(STRATEGIES)}')
        if not out:
            raise StartupError('parameter out (the collection bag folder) is required')
        try:
            self.robot = load_robot(robot_path or None)
        except RobotDescriptionError as exc:
            raise StartupError(str(exc)) from None
        self.out = Path(out)
        self.resume = (self.out / 'metadata.yaml').exists()
        if self.out.exists() and not self.resume and any(self.out.iterdir()):
            raise StartupError(f'{self.out}: exists and is not a collection bag')
        if self.resume:
            try:
                done = bag_custom_data(self.out).get('samples_committed', '0')
            except BagError as exc:
                raise StartupError(str(exc)) from None
            self.get_logger().info(f'resuming {self.out} at {done} samples')
        try:
            self.sampler = make_sampler(
                strategy, self.robot, self.seed, self.samples,
                priors=[p.strip() for p in prior.split(',') if p.strip()], settings=settings,
                progress=lambda line: self.get_logger().info(line))
        except ValueError as exc:    # a prior that is not a usable take, too few samples
            raise StartupError(str(exc)) from None
        self.backend = RosFaceBackend(self.robot, node=self,
                                      settle_time=None if settle < 0 else settle)
        self.result: CollectionResult | None = None
        self.error: str | None = None
        self._worker = threading.Thread(target=self._collect, daemon=True)
        self._worker.start()

    def _collect(self) -> None:
        try:
            result = self.result = collect(
                self.backend, self.robot, self.out, self.samples, self.seed,
                resume=self.resume or self.out.exists(), checkpoint_every=self.checkpoint_every,
                face_spec='ros', progress=None, settle=self.settle,
                settle_time=self.backend.settle_time,
                warn=lambda text: self.get_logger().warning(text),
                sampler=self.sampler,
            )
        except BagSpaceError as exc:
            # The disk is full: the bag is as of its last checkpoint. The node stays up (a
            # launch file would otherwise restart it into the same full disk); restart it once
            # there is space and it resumes.
            self.error = str(exc)
            self.get_logger().error(f'collection stopped, node idle: {exc}')
            return
        except (FaceBackendError, BagError, SettleError, ValueError) as exc:
            self.error = str(exc)
            self.get_logger().error(f'collection stopped: {exc}')
        else:
            self.get_logger().info(f'{self.out}: {result.samples} samples '
                                   f'({result.new_samples} new), complete')
        if self.exit_when_done or self.error:
            rclpy.try_shutdown(context=self.context)

    def exit_status(self) -> int:
        """1 when the collection failed (not when it was stopped while waiting), else 0."""
        return 1 if self.error and 'stopped while waiting' not in self.error else 0

    def destroy_node(self) -> None:
        """Make a running collection give up, wait for it, then stop."""
        self.backend.stop()
        self._worker.join(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """The `collector` executable: run the node until SIGINT."""
    return run_node(CollectorNode, 'collector', args, exit_status=CollectorNode.exit_status)


if __name__ == '__main__':
    sys.exit(main())
