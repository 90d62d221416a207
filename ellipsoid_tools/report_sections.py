"""
Sections of docs/results.md that one benchmark owns and the others keep.

``bench paper`` writes the whole report; ``bench tracking`` owns the text between its markers.
Each writer goes through :func:`write_section` / :func:`keep_sections`, so a run of one never
erases the other's last results.
"""
from __future__ import annotations

from pathlib import Path

TRACKING = ('<!-- bench tracking: begin -->', '<!-- bench tracking: end -->')
OWNED_SECTIONS = (TRACKING,)


def section_of(text: str, markers: tuple[str, str]) -> str | None:
    """Return the text between ``markers`` (without them), or None when they are absent."""
    begin, end = markers
    if begin not in text or end not in text.split(begin, 1)[1]:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].strip('\n')


def with_section(text: str, markers: tuple[str, str], body: str) -> str:
    """Return ``text`` with ``body`` between ``markers``, appended at the end when absent."""
    begin, end = markers
    if section_of(text, markers) is not None:
        head, rest = text.split(begin, 1)
        tail = rest.split(end, 1)[1]
    else:
        head, tail = text.rstrip('\n') + ('\n\n' if text.strip() else ''), '\n'
    return f'{head}{begin}\n{body}\n{end}{tail}'


def write_section(path: Path, markers: tuple[str, str], body: str) -> None:
    """Replace the text between ``markers`` in ``path`` (append the markers when missing)."""
    old = path.read_text(encoding='utf-8') if path.exists() else ''
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(with_section(old, markers, body), encoding='utf-8')


def keep_sections(path: Path, new_text: str) -> str:
    """Return ``new_text`` with every owned section that ``path`` holds today carried over."""
    old = path.read_text(encoding='utf-8') if path.exists() else ''
    for markers in OWNED_SECTIONS:
        body = section_of(old, markers)
        if body is not None and section_of(new_text, markers) is None:
            new_text = with_section(new_text, markers, body)
    return new_text
