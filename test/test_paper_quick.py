"""
``ellipsoid-nav bench paper --quick`` writes a complete, well-formed report to a scratch path.

The quick run goes to ``build/paper-quick/results.md`` (no ``--out``), from the checkout's root
as ``make paper QUICK=1`` runs it, and must leave the committed ``docs/results.md`` and its PNGs
byte for byte as they were.
"""
import hashlib
import os
from pathlib import Path
import re
import subprocess

from ellipsoid_tools import cli
from ellipsoid_tools.paper import QUICK_OUT
import pytest

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
ROOT = Path(__file__).resolve().parent.parent
COMMITTED = sorted((ROOT / 'docs').glob('results*'))


def _digests(paths: list[Path]) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


@pytest.fixture(scope='module')
def quick_run():
    before = _digests(COMMITTED)
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        assert cli.main(['bench', 'paper', '--quick', '--jobs', '2']) == 0
    finally:
        os.chdir(cwd)
    return ROOT / QUICK_OUT, before


@pytest.fixture(scope='module')
def report(quick_run) -> Path:
    return quick_run[0]


def test_a_quick_run_leaves_the_committed_report_alone(quick_run):
    path, before = quick_run
    assert path.is_file() and path.resolve() != (ROOT / 'docs' / 'results.md').resolve()
    assert 'docs/results.md' in [str(p.relative_to(ROOT)) for p in COMMITTED]
    assert _digests(COMMITTED) == before
    assert sorted((ROOT / 'docs').glob('results*')) == COMMITTED     # no new files in docs/


def test_the_report_names_this_checkout_and_its_files(report):
    text = report.read_text()
    assert f'--quick --jobs 2 --out {QUICK_OUT}' in text
    head = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    if head:
        assert f'Git commit: `{head}' in text
    for path, digest in re.findall(r'`(config/scenarios/[\w-]+\.yaml)` \(sha256 (\w+)\)', text):
        assert hashlib.sha256((ROOT / path).read_bytes()).hexdigest().startswith(digest), path


def test_the_report_has_every_section(report):
    text = report.read_text()
    for heading in ('# Results', '## Table II', '## Baseline parameter search',
                    '## Motion estimation (Map-2)', '## Compute time (ours)', '## Random suite',
                    '## Lidar sensing'):
        assert heading in text, heading
    assert re.search(r'Git commit: `([0-9a-f]{40}|unknown)', text)
    assert 'Machine: ' in text and 'cores available' in text
    assert 'config/scenarios/map-1.yaml' in text and 'seeds 1000' in text


def test_table_two_has_a_cell_per_map_and_method(report):
    text = report.read_text()
    table = text.split('## Table II')[1].split('\n\n')[2].splitlines()
    assert table[0].startswith('| Method | map-1') and 'map-3' in table[0]
    rows = {line.split('|')[1].strip(): line for line in table[2:]}
    assert set(rows) == {'Ours', 'DBSCAN'}
    for line in rows.values():
        cells = [c.strip() for c in line.strip('|').split('|')[1:]]
        assert len(cells) == 2
        for cell in cells:
            pattern = r'(\d+\.\d\d|- \((collided|timeout|error)\)) / [\d.\-]*'
            assert re.fullmatch(pattern, cell), cell


def test_the_figures_exist_and_are_pngs(report):
    text = report.read_text()
    images = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text)
    assert len(images) == 3
    for name in images:
        path = report.parent / name
        assert path.read_bytes()[:8] == PNG_MAGIC, name


def test_the_motion_error_and_random_tables_are_filled(report):
    text = report.read_text()
    motion = text.split('## Motion estimation (Map-2)')[1]
    for frame in (1, 3, 5, 10):
        assert re.search(rf'^\| {frame} \| [\d.]+ \|', motion, re.M), frame
    random_part = text.split('## Random suite')[1]
    assert re.search(r'^\| Ours \| 3 \| \d+ % \|', random_part, re.M)
    assert re.search(r'^\| DBSCAN \| 3 \| \d+ % \|', random_part, re.M)


def test_the_lidar_section_reports_both_sensing_modes_and_why_episodes_failed(report):
    lidar = report.read_text().split('## Lidar sensing')[1]
    maps = lidar.split('### Maps in lidar sensing')[1].split('\n\n')[1].splitlines()
    assert maps[0] == '| planner profile | map-1 | map-3 |'
    for cell in [c.strip() for c in maps[2].strip('|').split('|')[1:]]:
        assert re.fullmatch(r'\d+\.\d\d|- \((collided|timeout|error)\)', cell), cell
    suite = lidar.split('### Random suite in both sensing modes')[1]
    assert re.search(r'^\| map \| [^|]+ \| 3 \| \d+ % \|', suite, re.M)
    assert re.search(r'^\| lidar \| [^|]+ \| 3 \| \d+ % \|', suite, re.M)
    why = lidar.split('### Why lidar episodes did not reach the goal')[1]
    failed = len(re.findall(r'- \((collided|timeout|error)\)', lidar))
    assert why.count('\n- ') >= failed
    assert failed or 'Every lidar episode reached the goal.' in why
