"""
Provenance of a benchmark run: the machine, the git commit and the scenario files.

Both reports (``bench paper`` and ``bench speed``) name the machine they ran on; the paper report
also names the commit and the scenario files, so a reader can reproduce its numbers.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
import platform
import subprocess
from typing import Iterable

from sim_world.scenario import resolve_scenario_path

REPO_ROOT = Path(__file__).resolve().parents[1]


def machine_description() -> str:
    """Return 'CPU model, N cores (nproc), Python, OS' from /proc/cpuinfo and os."""
    model = platform.processor() or 'unknown CPU'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()
    return (f'{model}, {cores} cores available (nproc), Python {platform.python_version()}, '
            f'{platform.system()} {platform.release()}')


def git_commit() -> str:
    """Return ``git rev-parse HEAD`` (+ a note when tracked files differ), or 'unknown'."""
    try:
        head = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=REPO_ROOT, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=REPO_ROOT, capture_output=True, text=True, timeout=10).stdout
        return head + (' (working tree has uncommitted changes)' if dirty.strip() else '')
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


def scenario_files(maps: Iterable[str]) -> list[tuple[str, str]]:
    """Return ``(path, sha256[:12])`` of each map's scenario file (path relative to the repo)."""
    rows = []
    for name in maps:
        path = resolve_scenario_path(name)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
        try:
            shown = str(path.resolve().relative_to(REPO_ROOT))
        except ValueError:
            shown = str(path)
        rows.append((shown, digest))
    return rows
