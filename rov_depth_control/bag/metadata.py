"""
``metadata.yaml`` of a rosbag2 bag (``rosbag2_bagfile_information`` version 9).

Its file and topic entries, the mapping, and writing it atomically.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import BinaryIO, List, Mapping, Optional, Sequence, Union

import yaml

from . import BagWriteError

ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
MESSAGE_ENCODING = 'cdr'
METADATA_FILE = 'metadata.yaml'

PathLike = Union[str, os.PathLike]


@dataclass
class TopicSummary:
    """One entry of ``topics_with_message_count``."""

    name: str
    type: str  # noqa: A003 (the metadata.yaml key; a field used by writer.py)
    offered_qos_profiles: List[dict] = field(default_factory=list)
    type_description_hash: str = ''
    message_count: int = 0


@dataclass
class FileSummary:
    """One entry of ``files``: log-time span [ns] and message count of a storage file."""

    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


def metadata_dict(files: Sequence[FileSummary], topics: Sequence[TopicSummary],
                  custom_data: Optional[Mapping[str, str]] = None) -> dict:
    """Return the ``rosbag2_bagfile_information`` mapping (version 9) of a bag."""
    spans = [(f.starting_time_ns, f.starting_time_ns + f.duration_ns)
             for f in files if f.message_count]
    start = min(s for s, _ in spans) if spans else 0
    end = max(e for _, e in spans) if spans else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name,
                                'type': t.type,
                                'serialization_format': MESSAGE_ENCODING,
                                'offered_qos_profiles': [dict(q) for q in t.offered_qos_profiles],
                                'type_description_hash': t.type_description_hash},
             'message_count': t.message_count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [{'path': f.path,
                   'starting_time': {'nanoseconds_since_epoch': f.starting_time_ns},
                   'duration': {'nanoseconds': f.duration_ns},
                   'message_count': f.message_count} for f in files],
        'custom_data': {str(k): str(v) for k, v in custom_data.items()} if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


def dump_yaml(value) -> str:
    """YAML as rosbag2 writes it: keys in order, block style."""
    return yaml.safe_dump(value, sort_keys=False, default_flow_style=False)


def fsync_dir(path: Path) -> None:
    """Call fsync on a directory, so that a file created or renamed in it survives a power loss."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_metadata(bag_dir: PathLike, info: dict, reserved: Optional[BinaryIO] = None) -> Path:
    """
    Write ``metadata.yaml`` atomically (temporary file, fsync, rename).

    ``reserved`` is the temporary file (``metadata.yaml.tmp``) already open,
    its room held by the writer (blocks allocated ahead): written from its
    start and truncated, it needs no free space. A write that fails leaves no
    temporary file.
    """
    bag_dir = Path(bag_dir)
    path = bag_dir / METADATA_FILE
    tmp = bag_dir / f'{METADATA_FILE}.tmp'
    data = dump_yaml({'rosbag2_bagfile_information': info}).encode('utf-8')
    try:
        with (reserved if reserved is not None else open(tmp, 'wb')) as f:
            f.seek(0)
            f.write(data)
            f.truncate()  # and gives back the room not written into
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(bag_dir)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise BagWriteError(f'cannot write {path}: {exc.strerror or exc}') from None
    return path
