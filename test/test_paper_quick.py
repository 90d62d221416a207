"""``ellipsoid-nav bench paper --quick`` writes a complete, well-formed report, not numbers."""
import re
from pathlib import Path

import pytest

from ellipsoid_tools import cli

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp('paper') / 'results.md'
    assert cli.main(['bench', 'paper', '--quick', '--jobs', '2', '--out', str(out)]) == 0
    return out


def test_the_report_has_every_section(report):
    text = report.read_text()
    for heading in ('# Results', '## Table II', '## Baseline parameter search',
                    '## Motion estimation (Map-2)', '## Compute time (ours)', '## Random suite'):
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
