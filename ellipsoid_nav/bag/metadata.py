"""
rosbag2 ``metadata.yaml`` (version 9) and the QoS profile maps it and MCAP channels carry.

Format facts (rosbag2 jazzy, ``rosbag2_storage/yaml.hpp`` and ``qos.cpp``):

- version 9 writes ``offered_qos_profiles`` in ``metadata.yaml`` as a YAML *list* of maps, and
  in the MCAP channel metadata as that list dumped to a YAML *string*;
- policies are strings from ``rmw_qos_*_policy_to_str`` (``keep_last``, ``reliable``,
  ``transient_local``, ``automatic``, ...); versions <= 8 wrote the rmw enum integers, which
  :func:`normalize_qos` turns into the same strings when reading old bags;
- durations are ``{sec, nsec}``; Fast DDS reports "infinite" as ``{9223372036, 854775807}``.

No rclpy here: :func:`qos_profile_to_dict` takes any object shaped like ``rclpy.qos.QoSProfile``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
STORAGE_MCAP = 'mcap'
SERIALIZATION_CDR = 'cdr'

INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}  # RMW_DURATION_INFINITE

# rmw enum integers (metadata <= v8) -> the strings v9 writes.
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 2: 'manual_by_node', 3: 'manual_by_topic',
               4: 'unknown', 5: 'best_available'}
_POLICIES = {'history': _HISTORY, 'reliability': _RELIABILITY, 'durability': _DURABILITY,
             'liveliness': _LIVELINESS}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def make_qos_dict(reliability: str = 'reliable', durability: str = 'volatile', depth: int = 10,
                  history: str = 'keep_last') -> dict[str, Any]:
    """
    Return one offered-QoS map in the v9 shape, durations "infinite" as DDS reports them.

    :param reliability: ``reliable`` or ``best_effort``.
    :param durability: ``volatile`` or ``transient_local``.
    :param depth: history depth [messages].
    :param history: ``keep_last`` or ``keep_all``.
    """
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(INFINITE_DURATION),
        'lifespan': dict(INFINITE_DURATION),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(INFINITE_DURATION),
        'avoid_ros_namespace_conventions': False,
    }


def _duration_dict(duration: Any) -> dict[str, int]:
    nanoseconds = int(duration.nanoseconds)
    return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}


def qos_profile_to_dict(profile: Any) -> dict[str, Any]:
    """
    Convert an ``rclpy.qos.QoSProfile`` (duck-typed) into the v9 QoS map.

    rclpy's policy enums are named like rmw's strings (``KEEP_LAST`` -> ``keep_last``).
    """
    return {
        'history': profile.history.name.lower(),
        'depth': int(profile.depth),
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': _duration_dict(profile.deadline),
        'lifespan': _duration_dict(profile.lifespan),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': _duration_dict(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def normalize_qos(profiles: str | Iterable[Mapping[str, Any]] | None) -> list[dict[str, Any]]:
    """
    Parse offered QoS profiles of any metadata version into a list of v9 maps.

    :param profiles: a YAML string (v4..v8, and MCAP channel metadata), a list (v9) or ``None``.
    :raises ValueError: when the text is not a YAML list of maps.
    """
    if profiles is None or profiles == '':
        return []
    if isinstance(profiles, str):
        try:
            profiles = yaml.safe_load(profiles)
        except yaml.YAMLError as error:
            raise ValueError(f'offered_qos_profiles is not YAML: {error}') from error
        if profiles is None:
            return []
    if not isinstance(profiles, list):
        raise ValueError(f'offered_qos_profiles is not a list: {profiles!r}')
    result = []
    for item in profiles:
        if not isinstance(item, Mapping):
            raise ValueError(f'offered_qos_profiles entry is not a map: {item!r}')
        profile = dict(item)
        for key, names in _POLICIES.items():
            value = profile.get(key)
            if isinstance(value, int) and not isinstance(value, bool):
                profile[key] = names.get(value, 'unknown')
        result.append(profile)
    return result


def dump_qos_string(profiles: list[dict[str, Any]]) -> str:
    """Dump QoS maps to the YAML string that MCAP channel metadata carries (``YAML::Dump``)."""
    if not profiles:
        return '[]'
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).rstrip('\n')


@dataclass
class TopicRecord:
    """What ``metadata.yaml`` says about one topic (``topic_metadata`` + ``message_count``)."""

    name: str
    type_name: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ''
    serialization_format: str = SERIALIZATION_CDR
    message_count: int = 0


@dataclass
class FileRecord:
    """One storage file of a bag: relative path, first log time [ns], duration [ns], count."""

    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int


def build_metadata(topics: Iterable[TopicRecord], files: list[FileRecord],
                   storage_identifier: str = STORAGE_MCAP, ros_distro: str = 'jazzy',
                   custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
    """
    Return the ``rosbag2_bagfile_information`` mapping (v9) with every field rosbag2 writes.

    Bag start and duration span all files; an empty bag starts at 0 with duration 0.
    """
    topics = list(topics)
    counted = [f for f in files if f.message_count > 0]
    start = min((f.starting_time_ns for f in counted), default=0)
    end = max((f.starting_time_ns + f.duration_ns for f in counted), default=start)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': storage_identifier,
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t.name,
                    'type': t.type_name,
                    'serialization_format': t.serialization_format,
                    'offered_qos_profiles': list(t.offered_qos_profiles),
                    'type_description_hash': t.type_description_hash,
                },
                'message_count': t.message_count,
            } for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [
            {
                'path': f.path,
                'starting_time': {'nanoseconds_since_epoch': f.starting_time_ns},
                'duration': {'nanoseconds': f.duration_ns},
                'message_count': f.message_count,
            } for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ros_distro,
    }


class _RosbagDumper(yaml.SafeDumper):
    """Indent block sequences under their key and write null as ``~``, like yaml-cpp does."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


_RosbagDumper.add_representer(
    type(None), lambda dumper, _: dumper.represent_scalar('tag:yaml.org,2002:null', '~'))


def dump_metadata(information: Mapping[str, Any]) -> str:
    """Dump ``rosbag2_bagfile_information`` the way rosbag2 lays out ``metadata.yaml``."""
    return yaml.dump({'rosbag2_bagfile_information': dict(information)}, Dumper=_RosbagDumper,
                     sort_keys=False, default_flow_style=False, allow_unicode=True)


def dump_serialized_metadata(information: Mapping[str, Any]) -> str:
    """Dump the inner mapping, as rosbag2's MCAP plugin stores it in its ``rosbag2`` record."""
    return yaml.dump(dict(information), Dumper=_RosbagDumper, sort_keys=False,
                     default_flow_style=False, allow_unicode=True).rstrip('\n')


def write_metadata(bag_dir: Path, information: Mapping[str, Any]) -> Path:
    """Write ``metadata.yaml`` atomically (temp file + rename) and return its path."""
    path = Path(bag_dir) / METADATA_FILE
    temporary = path.with_suffix('.yaml.tmp')
    temporary.write_text(dump_metadata(information), encoding='utf-8')
    temporary.replace(path)
    return path


def read_metadata(bag_dir: Path) -> dict[str, Any] | None:
    """
    Return the ``rosbag2_bagfile_information`` mapping of a bag directory, or ``None``.

    :raises ValueError: when the file exists but is not rosbag2 metadata.
    """
    path = Path(bag_dir) / METADATA_FILE
    if not path.is_file():
        return None
    with open(path, encoding='utf-8') as stream:
        document = yaml.safe_load(stream) or {}
    information = document.get('rosbag2_bagfile_information') if isinstance(document, dict) \
        else None
    if not isinstance(information, dict):
        raise ValueError(f'{path}: no rosbag2_bagfile_information mapping')
    return information


def topic_records(information: Mapping[str, Any]) -> list[TopicRecord]:
    """Return the topics of a parsed ``metadata.yaml`` (any version >= 4) as records."""
    records = []
    for entry in information.get('topics_with_message_count') or []:
        meta = entry.get('topic_metadata', {})
        records.append(TopicRecord(
            name=str(meta.get('name', '')),
            type_name=str(meta.get('type', '')),
            offered_qos_profiles=normalize_qos(meta.get('offered_qos_profiles')),
            type_description_hash=str(meta.get('type_description_hash') or ''),
            serialization_format=str(meta.get('serialization_format', '')),
            message_count=int(entry.get('message_count', 0))))
    return records
