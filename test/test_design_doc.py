"""Every ``DESIGN §N`` the code and configs cite is a section of docs/design.md."""
from pathlib import Path
import re

ROOT = Path(__file__).resolve().parent.parent
CITATION = re.compile(r'DESIGN §(\d+)')
SOURCES = ('ellipsoid_common', 'ellipsoid_perception', 'ellipsoid_planner', 'sim_world',
           'ellipsoid_nav', 'ellipsoid_tools', 'config', 'launch')


def _citations() -> dict[str, set[int]]:
    found: dict[str, set[int]] = {}
    files = [p for name in SOURCES for p in (ROOT / name).rglob('*')
             if p.suffix in ('.py', '.yaml') and p.is_file()] + [ROOT / 'Makefile']
    for path in files:
        numbers = {int(n) for n in CITATION.findall(path.read_text(encoding='utf-8'))}
        if numbers:
            found[str(path.relative_to(ROOT))] = numbers
    return found


def test_every_design_citation_names_a_section_of_the_design_doc():
    headings = {int(n) for n in re.findall(r'^## (\d+)\. ', (ROOT / 'docs' / 'design.md')
                                           .read_text(encoding='utf-8'), re.MULTILINE)}
    citations = _citations()
    assert citations, 'no DESIGN citation found: the pattern is wrong'
    missing = {f: sorted(n - headings) for f, n in citations.items() if n - headings}
    assert not missing, f'cited sections that docs/design.md lacks: {missing}'


def test_the_readme_links_the_design_doc():
    assert '(docs/design.md)' in (ROOT / 'README.md').read_text(encoding='utf-8')
