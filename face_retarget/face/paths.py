"""Where the package's own files (robot descriptions, parameter files) live once installed."""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = 'face_retarget'


def share_directories() -> list[Path]:
    """Candidate share/face_retarget folders, most specific first.

    A colcon install is found through the ament index; a venv install puts data_files under
    sys.prefix; a source checkout (editable install, tests) has config/ beside the package.
    """
    candidates: list[Path] = [Path(__file__).resolve().parents[2]]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)))
    except Exception:  # not installed through colcon, or AMENT_PREFIX_PATH unset
        pass
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE)
    return candidates


def config_file(name: str) -> Path:
    """Path of a file in the package's config/ folder; FileNotFoundError names the places."""
    tried = []
    for base in share_directories():
        path = base / 'config' / name
        if path.is_file():
            return path
        tried.append(str(path))
    raise FileNotFoundError(f'config file {name!r} not found; looked in: {", ".join(tried)}')
