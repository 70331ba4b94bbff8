"""
Read rosbag2 bags into the analysis contract ``{topic: Series}``.

Reading goes through rosbags (``rosbags.rosbag2.Reader`` and the Jazzy
typestore), so bags recorded on real ROS 2 systems, MCAP or sqlite3, work as
well as ours. Every failure is a :class:`~rov_depth_control.bag.BagError` with
a one-line message naming the problem.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Dict, List, Mapping, NamedTuple, Optional, Tuple, Union

import numpy as np
import yaml

from . import BagError
from .definitions import jazzy_typestore
from .metadata import METADATA_FILE
from .. import topics
from ..analysis.series import Series
from ..cdr import decode_stamped

MCAP_MAGIC = b'\x89MCAP0\r\n'
# Footer record: opcode 0x02, length 20, then summary_start, summary_offset_start, crc.
_FOOTER_PREFIX = b'\x02\x14\x00\x00\x00\x00\x00\x00\x00'
_FOOTER_AND_MAGIC = len(_FOOTER_PREFIX) + 20 + len(MCAP_MAGIC)
# custom_data key of metadata.yaml: the scenario parameters the run was given, as JSON.
SCENARIO_KEY = 'rov_depth_control.scenario'


def repair_hint(bag_dir: Union[str, os.PathLike]) -> str:
    """Return the command that makes a crashed bag readable."""
    return f'run `rov-depth bag-repair {bag_dir}`'


def normalize_type(msgtype: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``; other names unchanged."""
    parts = msgtype.split('/')
    return f'{parts[0]}/msg/{parts[1]}' if len(parts) == 2 else msgtype


def mcap_is_complete(path: Union[str, os.PathLike]) -> bool:
    """Whether an .mcap file ends with a footer and the end magic (it was closed)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size < len(MCAP_MAGIC) + _FOOTER_AND_MAGIC:
            return False
        with open(path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
            f.seek(-_FOOTER_AND_MAGIC, os.SEEK_END)
            tail = f.read()
    except OSError:
        return False
    return (head == MCAP_MAGIC and tail.endswith(MCAP_MAGIC)
            and tail.startswith(_FOOTER_PREFIX))


def mcap_has_magic(path: Union[str, os.PathLike]) -> bool:
    """Whether a file starts with the MCAP magic (it is an MCAP file, complete or not)."""
    try:
        with open(path, 'rb') as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def _incomplete(file: Path, bag_dir: Path) -> BagError:
    # The same words as bag-repair's scanner for a file that is not MCAP at all:
    # repairing cannot help there.
    if not mcap_has_magic(file):
        return BagError(f'{file} is not an MCAP file (bad magic)')
    return BagError(f'{file} is truncated (recorder crashed?): {repair_hint(bag_dir)}')


def storage_files(bag_dir: Path) -> List[Path]:
    """Return the .mcap / .db3 files found in a directory."""
    return sorted(p for p in bag_dir.iterdir() if p.suffix in ('.mcap', '.db3') and p.is_file())


def load_metadata(bag_dir: Path) -> dict:
    """Load the ``rosbag2_bagfile_information`` mapping of ``bag_dir/metadata.yaml``."""
    path = bag_dir / METADATA_FILE
    try:
        doc = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = getattr(exc, 'strerror', None) or str(exc).splitlines()[0]
        raise BagError(f'cannot read {path}: {reason}') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict) or not isinstance(info.get('relative_file_paths'), list):
        raise BagError(f'{path} is not rosbag2 metadata (no rosbag2_bagfile_information '
                       'with relative_file_paths)')
    return info


def check_bag_dir(bag_dir: Union[str, os.PathLike]) -> Path:
    """
    Validate the layout of a bag directory before rosbags opens it.

    Raises
    ------
    BagError
        Missing path, not a directory, no metadata.yaml, a listed file missing,
        an .mcap file without the MCAP start magic (not MCAP at all), or one
        with it but without footer (a crashed recorder: repairable).

    """
    path = Path(bag_dir)
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    if not path.is_dir():
        raise BagError(f'bag {path} is not a directory (a rosbag2 bag is a directory '
                       'holding metadata.yaml)')
    if not (path / METADATA_FILE).is_file():
        files = storage_files(path)
        for file in files:
            if file.suffix == '.mcap' and not mcap_is_complete(file):
                raise _incomplete(file, path)
        if files:
            raise BagError(f'{path} has no {METADATA_FILE} (recorder stopped before closing the '
                           f'bag?): {repair_hint(path)}')
        raise BagError(f'{path} is not a rosbag2 bag: no {METADATA_FILE} and no .mcap/.db3 file')
    info = load_metadata(path)
    for name in info['relative_file_paths']:
        file = path / Path(str(name)).name
        if not file.is_file():
            raise BagError(f'{file} listed in {METADATA_FILE} is missing')
        if file.suffix == '.mcap' and not mcap_is_complete(file):
            raise _incomplete(file, path)
    return path


class BagInfo(NamedTuple):
    """What metadata.yaml says about a bag."""

    path: Path
    counts: Dict[str, int]        # messages per topic
    types: Dict[str, str]         # ROS type per topic
    message_count: int
    start_ns: int                 # first log time [ns]
    duration_ns: int              # last minus first log time [ns]
    custom_data: Dict[str, str]
    ros_distro: Optional[str]
    storage: str                  # 'mcap' or 'sqlite3'


class _OpenBag:
    """Context manager around an open ``rosbags.rosbag2.Reader`` with one-line errors."""

    def __init__(self, bag_dir: Union[str, os.PathLike]):
        self.path = check_bag_dir(bag_dir)
        from rosbags.rosbag2 import Reader
        self.reader = Reader(self.path)

    def __enter__(self):
        from rosbags.rosbag2 import ReaderError
        try:
            self.reader.open()
        except (ReaderError, OSError, KeyError, ValueError) as exc:
            raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None
        return self.reader

    def __exit__(self, *exc_info):
        self.reader.close()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def read_info(bag_dir: Union[str, os.PathLike]) -> BagInfo:
    """
    Per-topic message counts and the other metadata of a bag.

    Raises
    ------
    BagError
        See :func:`check_bag_dir`; also metadata rosbags cannot parse.

    """
    bag = _OpenBag(bag_dir)
    with bag as reader:
        counts: Dict[str, int] = {}
        types: Dict[str, str] = {}
        for conn in reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
            types[conn.topic] = conn.msgtype
        custom = reader.storage.metadata.custom or {}
        has_messages = reader.message_count > 0
        return BagInfo(path=bag.path, counts=counts, types=types,
                       message_count=reader.message_count,
                       start_ns=reader.start_time if has_messages else 0,
                       # rosbags reports last - first + 1
                       duration_ns=max(0, reader.duration - 1) if has_messages else 0,
                       custom_data={str(k): str(v) for k, v in custom.items()},
                       ros_distro=reader.ros_distro, storage=_storage_id(bag.path))


def _storage_id(path: Path) -> str:
    try:
        return str(load_metadata(path).get('storage_identifier', ''))
    except BagError:
        return ''


def _field_getter(path: str):
    names = path.split('.')

    def get(msg):
        for name in names:
            msg = getattr(msg, name)
        return msg
    return get


# Classic-CDR layout of the graph's stamped types after std_msgs/Header: the number of
# float64 fields and the index of the value field (topics.TOPICS) among them, as
# cdr.decode_stamped reads them.
_FLAT_LAYOUT = {
    ('geometry_msgs/msg/PointStamped', 'point.z'): (3, 2),
    ('geometry_msgs/msg/TwistStamped', 'twist.linear.z'): (6, 2),
    ('geometry_msgs/msg/AccelStamped', 'accel.linear.z'): (6, 2),
    ('geometry_msgs/msg/WrenchStamped', 'wrench.force.z'): (6, 2),
}


def _read_samples(reader, conns, known, getters, path: Path
                  ) -> Tuple[Dict[str, list], Dict[str, list], Dict[str, list]]:
    """(stamps, values, log times) per topic of the messages of ``conns``."""
    typestore = jazzy_typestore()
    stamps: Dict[str, list] = {t: [] for t in getters}
    values: Dict[str, list] = {t: [] for t in getters}
    recv: Dict[str, list] = {t: [] for t in getters}
    # rosbags' deserializer costs ~100 us a message; the flat layout of the graph's
    # types is read directly, checked against the deserializer on each connection's
    # first message, and anything else goes through the deserializer.
    flat: Dict[int, Optional[Tuple[int, int]]] = {}

    def slow(conn, raw):
        msg = typestore.deserialize_cdr(raw, normalize_type(conn.msgtype))
        stamp = msg.header.stamp
        return stamp.sec * 1_000_000_000 + stamp.nanosec, float(getters[conn.topic](msg))

    try:
        for conn, log_time, raw in reader.messages(connections=conns):
            if conn.id not in flat:
                layout = _FLAT_LAYOUT.get(tuple(known[conn.topic]))
                checked = layout and decode_stamped(raw, *layout)
                flat[conn.id] = layout if checked and checked == slow(conn, raw) else None
            layout = flat[conn.id]
            sample = (decode_stamped(raw, *layout) if layout else None) or slow(conn, raw)
            stamps[conn.topic].append(sample[0])
            values[conn.topic].append(sample[1])
            recv[conn.topic].append(log_time)
    except BagError:
        raise
    except Exception as exc:  # rosbags raises various types on corrupt data
        raise BagError(f'cannot read messages of {path}: {_one_line(exc)}') from None
    return stamps, values, recv


def read_series(bag_dir: Union[str, os.PathLike],
                known: Mapping[str, Tuple[str, str]] = topics.TOPICS) -> Dict[str, Series]:
    """
    Read the value field of every known stamped topic with messages in a bag.

    Other topics (the controller's String status, anyone's) are left alone:
    see :func:`read_statuses` for the status.

    Parameters
    ----------
    bag_dir : path
        The bag directory.
    known : mapping
        topic -> (ROS type, value field) to read: the analysed topics by
        default, ``topics.GRAPH_TOPICS`` for /rov/thrust_applied as well.

    Returns
    -------
    dict
        topic -> :class:`~rov_depth_control.analysis.series.Series` with header
        stamps [ns] (int64), values (float64) and log (receive) times [ns] (int64),
        in the order of ``known``.

    Raises
    ------
    BagError
        Unreadable or crashed bag, a known topic with another type, a bag with
        none of this project's topics, or one without messages on them.

    """
    bag = _OpenBag(bag_dir)
    with bag as reader:
        present = sorted({c.topic for c in reader.connections})
        conns = [c for c in reader.connections if c.topic in known]
        if not conns:
            found = ', '.join(present[:5]) + (', ...' if len(present) > 5 else '') or 'no topic'
            raise BagError(f"{bag.path} holds none of this project's topics (such as "
                           f'{topics.DEPTH}); it has: {found}')
        for conn in conns:
            expected = known[conn.topic][0]
            if normalize_type(conn.msgtype) != expected:
                raise BagError(f'topic {conn.topic} in {bag.path} has type {conn.msgtype}, '
                               f'expected {expected}')
        getters = {t: _field_getter(known[t][1]) for t in {c.topic for c in conns}}
        stamps, values, recv = _read_samples(reader, conns, known, getters, bag.path)
    series = {t: Series(np.asarray(stamps[t], dtype=np.int64),
                        np.asarray(values[t], dtype=np.float64),
                        np.asarray(recv[t], dtype=np.int64))
              for t in sorted(getters, key=list(known).index) if stamps[t]}
    if not series:
        raise BagError(f'{bag.path} holds no messages on its topics '
                       f'({", ".join(sorted(getters))})')
    return series


def read_statuses(bag_dir: Union[str, os.PathLike], topic: str = topics.CONTROLLER_STATUS
                  ) -> List[Tuple[int, str]]:
    """
    Read the std_msgs/String messages of a status topic: one per change of mode.

    Parameters
    ----------
    bag_dir : path
        The bag directory.
    topic : str
        The status topic (the controller's by default).

    Returns
    -------
    list of (int, str)
        (time [ns], text) of each message in time order; each starts an episode
        lasting until the next one. The time is the MCAP publish time (the
        writer's send time, as rosbag2 records it: the status history a
        transient-local subscriber is sent when it joins keeps the times the
        modes began) where the bag has one, else the receive (log) time. Empty
        when the bag does not have the topic (a bag recorded without it).

    Raises
    ------
    BagError
        Unreadable or crashed bag, or the topic with a type other than String.

    """
    bag = _OpenBag(bag_dir)
    with bag as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn in conns:
            if normalize_type(conn.msgtype) != topics.CONTROLLER_STATUS_TYPE:
                raise BagError(f'topic {topic} in {bag.path} has type {conn.msgtype}, '
                               f'expected {topics.CONTROLLER_STATUS_TYPE}')
        if not conns:
            return []
        typestore = jazzy_typestore()
        out = []
        try:
            if _storage_id(bag.path) == 'mcap':
                messages = _mcap_messages(bag.path, topic)
            else:
                messages = ((log_time, 0, raw)
                            for _, log_time, raw in reader.messages(connections=conns))
            for log_time, publish_time, raw in messages:
                msg = typestore.deserialize_cdr(raw, topics.CONTROLLER_STATUS_TYPE)
                out.append((int(publish_time if publish_time > 0 else log_time), str(msg.data)))
        except Exception as exc:  # rosbags and mcap raise various types on corrupt data
            raise BagError(f'cannot read messages of {bag.path}: {_one_line(exc)}') from None
    out.sort(key=lambda m: m[0])  # stable: equal times keep the bag's order
    return out


def _mcap_messages(bag_dir: Path, topic: str):
    """(log time, publish time, data) of ``topic`` in the bag's MCAP files."""
    from mcap.reader import make_reader
    for path in storage_files(bag_dir):
        with open(path, 'rb') as f:
            for _, _, message in make_reader(f).iter_messages(topics=[topic]):
                yield message.log_time, message.publish_time, message.data


def read_scenario(info: BagInfo) -> Dict[str, object]:
    """
    Return the scenario parameters a bag's recorder was given (``SCENARIO_KEY``), or {}.

    Parameters
    ----------
    info : BagInfo
        From :func:`read_info`.

    Returns
    -------
    dict
        name -> value as given (not validated); {} when the bag does not say
        (another recorder, or a crashed one: metadata.yaml rebuilt by bag-repair
        has no custom data of the run).

    """
    text = info.custom_data.get(SCENARIO_KEY)
    if not text:
        return {}
    try:
        doc = json.loads(text)
    except ValueError:
        return {}
    return doc if isinstance(doc, dict) else {}
