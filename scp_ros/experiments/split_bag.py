"""
A rosbag2 bag written in splits that survive a crash (no ROS; the ``rosbags`` library).

rosbags keeps a bag's MCAP chunk and its index in memory and writes ``metadata.yaml`` on close,
so a killed process leaves an unreadable file. Here the bag directory follows rosbag2's split
layout (``<name>_0.mcap``, ``<name>_1.mcap``, ... listed in one ``metadata.yaml``, the
``max_bag_duration`` convention): each split is written by its own rosbags writer in
``.partial/``, closed (complete MCAP with summary) after ``split_duration`` s of log time, moved
next to the others, and ``metadata.yaml`` is rewritten (atomically) to list every finished
split. After a SIGKILL everything but the split in progress is readable by rosbags and
``ros2 bag``; :func:`finish_bag` (the ``bag_finish`` command) salvages what the unfinished split
holds and completes the metadata.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import shutil
from typing import Sequence

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import get_typestore, Stores
import yaml

PARTIAL = '.partial'


@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list[Qos] = field(default_factory=list)


class SplitBagWriter:
    """
    Writes serialized messages into ``path`` (a new directory), split by log time.

    Each split is one complete MCAP file of ``split_duration`` s of log time. Any I/O error raises
    (OSError or the rosbags error) and leaves the finished splits intact; :meth:`abort` then drops
    the split in progress.
    """

    def __init__(self, path: str | Path, split_duration: float,
                 custom_data: dict[str, str] | None = None):
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f'{self.path} exists already; a bag is never overwritten')
        self.split_ns = int(round(split_duration * 1e9))
        if self.split_ns <= 0:
            raise ValueError(f'split duration {split_duration!r} s must be positive')
        self.custom_data = dict(custom_data or {})
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.topics: dict[str, _Topic] = {}
        self.finished: list[Path] = []
        self._infos: list[dict] = []   # metadata entries of the finished splits
        self.messages = 0
        self._writer: Writer | None = None
        self._connections: dict[str, object] = {}
        self._split_start: int | None = None
        self.path.mkdir(parents=True)
        (self.path / PARTIAL).mkdir()

    def add_topic(self, name: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Declare a topic (``msgtype`` as ``pkg/msg/Name``); ``qos``: the offered profiles."""
        self.topics[name] = _Topic(name, msgtype, list(qos))

    def set_qos(self, name: str, qos: Sequence[Qos]) -> None:
        """Offered QoS profiles of a topic, recorded from the next split on."""
        self.topics[name].qos = list(qos)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        if self._split_start is not None and timestamp_ns - self._split_start >= self.split_ns:
            self.finish_split()
        if self._writer is None:
            self._open_split(timestamp_ns)
        connection = self._connections.get(topic)
        if connection is None:
            t = self.topics[topic]
            connection = self._writer.add_connection(t.name, t.msgtype, typestore=self.typestore,
                                                     offered_qos_profiles=t.qos)
            self._connections[topic] = connection
        self._writer.write(connection, timestamp_ns, data)
        self.messages += 1

    def _open_split(self, timestamp_ns: int) -> None:
        name = f'{self.path.name}_{len(self.finished)}'
        writer = Writer(self.path / PARTIAL / name, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        self._writer = writer
        self._connections = {}
        self._split_start = timestamp_ns

    def finish_split(self) -> None:
        """Close the split in progress and move it into the bag (no-op if none is open)."""
        writer, self._writer = self._writer, None
        self._split_start = None
        if writer is None:
            return
        writer.close()
        partial = writer.path
        mcap = partial / f'{partial.name}.mcap'
        target = self.path / mcap.name
        mcap.replace(target)
        shutil.rmtree(partial)
        self.finished.append(target)
        # only the new split is read: a rollover costs the same at the hundredth split as at
        # the first (rereading every split made a long lockstep run's recorder fall behind)
        self._infos.append(split_info(target))
        write_metadata(self.path, self._infos, self.custom_data)

    def close(self) -> None:
        self.finish_split()
        if not self.finished:
            write_metadata(self.path, [], self.custom_data)
        shutil.rmtree(self.path / PARTIAL, ignore_errors=True)

    def abort(self) -> None:
        """Stop writing after an error: the split in progress is dropped, the rest stays."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            except Exception:  # noqa: BLE001 - already failing: keep what is finished
                pass


def split_info(mcap: Path) -> dict:
    """Return the metadata entries (topics with counts, file) of one finished split file."""
    with Reader(mcap) as reader:
        return _info_of(reader, mcap.name)


def write_metadata(path: Path, infos: Sequence[dict], custom_data: dict[str, str] | None) -> None:
    """Write ``metadata.yaml`` of a bag made of the splits described by ``infos`` (atomically)."""
    topics: dict[str, dict] = {}
    for info in infos:
        for entry in info['topics_with_message_count']:
            name = entry['topic_metadata']['name']
            if name in topics:
                topics[name]['message_count'] += entry['message_count']
            else:
                topics[name] = {'topic_metadata': dict(entry['topic_metadata']),
                                'message_count': entry['message_count']}
    files = [f for info in infos for f in info['files']]
    start = min((f['starting_time']['nanoseconds_since_epoch'] for f in files), default=0)
    end = max((f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
               for f in files), default=0)
    meta = {'rosbag2_bagfile_information': {
        'version': 9, 'storage_identifier': 'mcap',
        'relative_file_paths': [f['path'] for f in files],
        'duration': {'nanoseconds': max(0, end - start)},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f['message_count'] for f in files),
        'topics_with_message_count': list(topics.values()),
        'compression_format': '', 'compression_mode': '',
        'files': files, 'custom_data': custom_data or None, 'ros_distro': 'rosbags'}}
    tmp = path / 'metadata.yaml.tmp'
    with tmp.open('w') as f:
        yaml.safe_dump(meta, f, default_flow_style=False, sort_keys=False)
    tmp.replace(path / 'metadata.yaml')


def _info_of(reader: Reader, filename: str) -> dict:
    """Metadata entries of one split from an open rosbags reader of its MCAP file."""
    counts: dict[str, int] = {}
    for c in reader.connections:
        counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
    seen = set()
    topics = []
    for c in reader.connections:
        if c.topic in seen:
            continue
        seen.add(c.topic)
        topics.append({'topic_metadata': {
            'name': c.topic, 'type': c.msgtype, 'serialization_format': 'cdr',
            'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
            'type_description_hash': c.digest}, 'message_count': counts[c.topic]})
    start, end = reader.start_time, reader.end_time
    if reader.message_count == 0:
        start = end = 0
    return {'topics_with_message_count': topics,
            'files': [{'path': filename, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': max(0, end - start)},
                       'message_count': reader.message_count}]}


def finish_bag(path: str | Path) -> tuple[int, int]:
    """
    Complete a bag whose recorder died.

    The unfinished split's readable messages become a finished split, and ``metadata.yaml`` lists
    every split. Returns (splits, messages).
    """
    path = Path(path)
    partial = path / PARTIAL
    finished = sorted((p for p in path.glob('*.mcap')), key=_split_index)
    if partial.is_dir():
        for leftover in sorted(partial.glob('*/*.mcap'), key=_split_index):
            salvaged = _salvage(leftover, path / leftover.name)
            if salvaged:
                finished.append(path / leftover.name)
        shutil.rmtree(partial)
    finished.sort(key=_split_index)
    if not finished:
        raise FileNotFoundError(f'{path}: no readable split')
    custom = None
    if (path / 'metadata.yaml').is_file():
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        custom = info.get('custom_data')
    write_metadata(path, [split_info(p) for p in finished], custom)
    with Reader(path) as reader:
        return len(finished), reader.message_count


def _split_index(p: Path) -> int:
    tail = p.stem.rsplit('_', 1)[-1]
    return int(tail) if tail.isdigit() else -1


def _salvage(source: Path, target: Path) -> int:
    """Copy the readable messages of an unfinished MCAP file into a complete one."""
    try:
        reader = Reader(source)
        reader.open()
    except Exception:  # noqa: BLE001 - nothing readable in it
        return 0
    count = 0
    tmp = target.parent / PARTIAL / f'salvage_{target.stem}'
    try:
        writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns = {}
        try:
            for conn, timestamp, data in reader.messages():
                if conn.topic not in conns:
                    conns[conn.topic] = writer.add_connection(
                        conn.topic, conn.msgtype, msgdef=conn.msgdef.data, rihs01=conn.digest,
                        offered_qos_profiles=conn.ext.offered_qos_profiles)
                writer.write(conns[conn.topic], timestamp, data)
                count += 1
        except Exception:  # noqa: BLE001 - the file ends mid-record: keep what came before
            pass
        writer.close()
    finally:
        reader.close()
    if count:
        (tmp / f'{tmp.name}.mcap').replace(target)
    return count
