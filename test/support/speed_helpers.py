"""Small real models for the tests that need a trained surrogate and its collection bag.

`quick_model` collects on the virtual face with data.collection.collect and trains with the
package's own trainer (method.training.fit_model: the paper's loss, Adam, best-validation
weights, the nearest-neighbour set and solver settings in the file), only smaller and shorter.
"""

from __future__ import annotations

from pathlib import Path

import torch

from face_retarget.data.collection import collect
from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.model import save_model
from face_retarget.method.training import TrainConfig, fit_model


def quick_model(
    out_dir: Path, *, samples: int = 600, epochs: int = 30, hidden: int = 32, depth: int = 2,
    seed: int = 0, batch: int = 128, lr: float = 2e-3,
) -> tuple[Path, Path]:
    """Collect `samples` on the virtual face, train a small surrogate; (model path, bag path)."""
    robot = load_robot()
    bag = out_dir / 'collection'
    collect(make_virtual_face(robot, seed=seed), robot, bag, samples, seed, checkpoint_every=500)
    torch.set_num_threads(1)  # two shared cores: threads only contend
    config = TrainConfig(hidden=hidden, depth=depth, lr=lr, batch=batch, max_epochs=epochs)
    bundle = fit_model(load_collection_bag(bag), [config], seed=seed)
    path = out_dir / 'model.pt'
    save_model(path, bundle)
    return path, bag


def _main() -> None:  # a bigger model for benchmarking by hand: python test/support/speed_helpers.py DIR
    import sys
    import time

    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    samples = int(sys.argv[2]) if len(sys.argv) > 2 else 6000
    epochs = int(sys.argv[3]) if len(sys.argv) > 3 else 60
    start = time.perf_counter()
    path, bag = quick_model(out, samples=samples, epochs=epochs, hidden=256, depth=4)
    print(f'{path} from {bag}: {time.perf_counter() - start:.0f} s')


if __name__ == '__main__':
    _main()
