"""Value types shared by the bag readers: a stored message, a topic, the format error."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


class BagFormatError(ValueError):
    """A bag we cannot read: unknown storage, compression, or a non-CDR serialization format."""


@dataclass(frozen=True)
class BagMessage:
    """
    One stored message, still serialized.

    :param topic: topic name.
    :param type_name: ``pkg/msg/Type``.
    :param log_time_ns: receive time [ns] (rosbag2's ``timestamp`` / MCAP ``log_time``).
    :param data: CDR bytes with the 4-byte encapsulation header.
    :param publish_time_ns: send time [ns] where the storage keeps it, else ``log_time_ns``.
    """

    topic: str
    type_name: str
    log_time_ns: int
    data: bytes
    publish_time_ns: int = 0


@dataclass(frozen=True)
class TopicInfo:
    """What a bag knows about one topic."""

    name: str
    type_name: str
    message_count: int
    serialization_format: str = 'cdr'
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ''

    @property
    def qos(self) -> list[dict[str, Any]]:
        """Short alias of ``offered_qos_profiles`` (v9 maps with string policy names)."""
        return self.offered_qos_profiles
