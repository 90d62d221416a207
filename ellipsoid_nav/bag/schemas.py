"""
Message definitions and type hashes for MCAP schemas, found in the installed ``share/`` dirs.

rosbag2 (Jazzy, ``LocalMessageDefinitionSource``) stores, per message type, the root ``.msg``
text followed by every dependency it names (depth first, each once, in sorted order per level),
each introduced by a line of 80 ``=`` and ``MSG: pkg/Type``. We build the same text from the
``.msg`` files that ship next to the Python message packages, so Foxglove, ``mcap-ros2-support``
and ``rosbags`` can decode our bags without the ROS packages installed.

No rclpy here: only files on disk.
"""
from __future__ import annotations

import functools
import importlib.util
import json
import os
from pathlib import Path
import re
import sys

DELIMITER = '=' * 80
# Same pattern rosbag2 uses: the type word at the start of a (non-comment) line.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$')


class DefinitionNotFoundError(LookupError):
    """No ``.msg`` file for a type in any share directory we know."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """
    Split ``pkg/msg/Type`` (or the short ``pkg/Type``) into ``(pkg, 'msg', Type)``.

    :raises ValueError: for names that are not ROS interface names.
    """
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise ValueError(f'not a ROS message type name: {type_name!r} (expected pkg/msg/Type)')
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def normalize_type_name(type_name: str) -> str:
    """Return the full ``pkg/msg/Type`` form of a type name."""
    package, namespace, name = split_type_name(type_name)
    return f'{package}/{namespace}/{name}'


def _prefix_candidates(package: str) -> list[Path]:
    """Install prefixes that may hold ``share/<package>``, most specific first."""
    prefixes: list[Path] = []
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py -> <prefix>
        prefixes.append(Path(spec.origin).resolve().parents[4])
    for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry:
            prefixes.append(Path(entry))
    prefixes.append(Path(sys.prefix))
    return prefixes


@functools.lru_cache(maxsize=None)
def share_directory(package: str) -> Path | None:
    """
    Return ``<prefix>/share/<package>`` for an installed interface package, or ``None``.

    ``ament_index_python`` needs ``AMENT_PREFIX_PATH``, which a plain venv does not set, so we
    look next to the Python package first, then along ``AMENT_PREFIX_PATH``, then ``sys.prefix``.
    """
    for prefix in _prefix_candidates(package):
        candidate = prefix / 'share' / package
        if candidate.is_dir():
            return candidate
    return None


def _interface_file(type_name: str, suffix: str) -> Path:
    package, namespace, name = split_type_name(type_name)
    share = share_directory(package)
    if share is None:
        raise DefinitionNotFoundError(f'{type_name}: package {package!r} is not installed')
    path = share / namespace / f'{name}{suffix}'
    if not path.is_file():
        raise DefinitionNotFoundError(f'{type_name}: no {path}')
    return path


@functools.lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """Return the ``.msg`` file text of one type (no dependencies)."""
    return _interface_file(type_name, '.msg').read_text(encoding='utf-8')


def msg_dependencies(text: str, package: str) -> list[str]:
    """
    Return the sorted, unique non-primitive field types a ``.msg`` text names (``pkg/Type``).

    :param package: package of the message, for unqualified names (``Header`` in std_msgs).
    """
    found = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """
    Return the full ``ros2msg`` definition of a type, as rosbag2 writes it into MCAP schemas.

    :param type_name: ``pkg/msg/Type``.
    :raises DefinitionNotFoundError: when the type's (or a dependency's) ``.msg`` is missing.
    """
    seen: set[str] = set()

    def append_recursive(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f'message definition of {type_name} nests too deep')
        package = split_type_name(name)[0]
        text = msg_text(name)
        result = text
        for dependency in msg_dependencies(text, package):
            short = '/'.join(split_type_name(dependency)[::2])
            if short in seen:
                continue
            seen.add(short)
            result += f'\n{DELIMITER}\nMSG: {short}\n' + append_recursive(dependency, depth - 1)
        return result

    return append_recursive(normalize_type_name(type_name), 50)


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """
    Return the ``RIHS01_…`` type hash from the installed ``<Type>.json``, or ``''``.

    An empty hash is what rosbag2 writes when it does not know one; readers accept it.
    """
    full_name = normalize_type_name(type_name)
    try:
        path = _interface_file(full_name, '.json')
        document = json.loads(path.read_text(encoding='utf-8'))
    except (DefinitionNotFoundError, OSError, ValueError):
        return ''
    for entry in document.get('type_hashes', []):
        if entry.get('type_name') == full_name:
            return str(entry.get('hash_string', ''))
    return ''
