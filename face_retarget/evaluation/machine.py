"""What machine produced a report: every generated report (EVALUATION.md, BENCHMARKS.md,
RELIABILITY.md) states it, since timings and even results depend on it."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo, else what `platform` knows)."""
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def git_commit(cwd: Path | None = None) -> str:
    """The short commit of the checkout holding this package, or 'unknown'."""
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                             text=True, cwd=cwd or Path(__file__).resolve().parents[2], timeout=5)
        return out.stdout.strip() or 'unknown'
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


def machine_info() -> dict[str, str]:
    """CPU, cores, memory, Python and library versions, date and commit."""
    info = {
        'date': datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC'),
        'host': platform.node(),
        'cpu': cpu_model(),
        'cores': str(os.cpu_count()),
        'os': f'{platform.system()} {platform.release()}',
        'python': platform.python_version(),
        'commit': git_commit(),
    }
    try:
        pages = os.sysconf('SC_PHYS_PAGES') * os.sysconf('SC_PAGE_SIZE')
        info['memory'] = f'{pages / 2**30:.0f} GiB'
    except (ValueError, OSError):
        pass
    if 'torch' in sys.modules:
        torch = sys.modules['torch']
        info['torch'] = torch.__version__
        info['torch threads'] = str(torch.get_num_threads())
        info['cuda'] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else 'none'
    return info


def machine_markdown(command: str | None = None) -> str:
    """A Markdown block for the top of a generated report."""
    lines = [f'- **{k}**: {v}' for k, v in machine_info().items()]
    if command:
        lines.append(f'- **command**: `{command}`')
    return '\n'.join(lines)
