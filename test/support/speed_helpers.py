"""Test-only stand-in for core/training.py (issue 3), used by the speed tests.

Collects on the virtual face with core.collection.collect and fits a SurrogateMLP with a plain
Adam + smooth L1 loop. It exists only until the real trainer lands on main; replace
`quick_model` by core/training.py then. Not used by the package.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from face_retarget.data.collection import collect
from face_retarget.data.dataset import load_collection_bag, split_indices
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.model import ModelBundle, SurrogateMLP, save_model


def quick_model(
    out_dir: Path, *, samples: int = 600, epochs: int = 30, hidden: int = 32, depth: int = 2,
    seed: int = 0, batch: int = 128,
) -> tuple[Path, Path]:
    """Collect `samples` on the virtual face, train a small surrogate; (model path, bag path)."""
    robot = load_robot()
    bag = out_dir / 'collection'
    collect(make_virtual_face(robot, seed=seed), robot, bag, samples, seed, checkpoint_every=500)
    data = load_collection_bag(bag)
    train, _, _ = split_indices(len(data), seed)
    x = torch.as_tensor(robot.normalise(data.commands[train]), dtype=torch.float32)
    y = torch.as_tensor(data.targets[train], dtype=torch.float32)
    torch.manual_seed(seed)
    model = SurrogateMLP(robot.num_actuators, hidden=hidden, depth=depth)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        for idx in torch.randperm(x.shape[0], generator=gen).split(batch):
            opt.zero_grad()
            torch.nn.functional.smooth_l1_loss(model(x[idx]), y[idx], beta=0.05).backward()
            opt.step()
    model.eval()
    path = out_dir / 'model.pt'
    save_model(path, ModelBundle(model, robot, data.robot_default,
                                 {'split_seed': seed, 'trainer': 'test/speed_helpers.py'}))
    return path, bag


def _main() -> None:  # a bigger model for benchmarking by hand: python test/speed_helpers.py DIR
    import sys
    import time

    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    samples = int(sys.argv[2]) if len(sys.argv) > 2 else 6000
    epochs = int(sys.argv[3]) if len(sys.argv) > 3 else 60
    start = time.perf_counter()
    path, bag = quick_model(out, samples=samples, epochs=epochs, hidden=256, depth=4)
    print(f'{path} from {bag}: {time.perf_counter() - start:.0f} s')
    np.set_printoptions(precision=3)


if __name__ == '__main__':
    _main()
