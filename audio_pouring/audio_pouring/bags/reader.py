# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Jazzy rosbag2 files (MCAP) without rosbag2: PyPI `rosbags` reads and writes them.

`write_sim_bag` records a simulated pour the way the graph publishes it
(`/audio` chunks with the rate in the layout label, truth on
`/sim/air_column`), for replay tests; `read_messages` gives raw CDR bytes
that a publisher can send as they are.
"""

from pathlib import Path
import resource

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer
from rosbags.typesys import get_types_from_msg
from rosbags.typesys import get_typestore
from rosbags.typesys import Stores

from ..core.contracts import AUDIO_LABEL
from ..core.contracts import INTERFACE_TYPES
from ..resources import share_file

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
OPEN_FILES_SPARE = 64  # files a reader keeps free beside a bag's segments (sockets, logs)


def _register_interface_types():
    """
    Teach TYPESTORE this graph's own messages, from the .msg files their package installs.

    Return {type: the file looked for} of those not found: a broken install of
    audio_pouring_interfaces; only the bags that hold them are refused.
    """
    missing = {}
    for msgtype in INTERFACE_TYPES:
        package, kind, name = msgtype.split('/')
        path = share_file(kind, f'{name}.msg', package=package)
        if path.is_file():
            TYPESTORE.register(get_types_from_msg(path.read_text(), msgtype))
        else:
            missing[msgtype] = str(path)
    return missing


UNREGISTERED_TYPES = _register_interface_types()
AUDIO_TYPE = 'std_msgs/msg/Float32MultiArray'
RANGE_TYPE = 'sensor_msgs/msg/Range'


def _audio_msg(samples, rate):
    T = TYPESTORE.types
    dim = T['std_msgs/msg/MultiArrayDimension'](
        label=AUDIO_LABEL.format(rate=rate), size=len(samples), stride=len(samples)
    )
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[dim], data_offset=0)
    return T[AUDIO_TYPE](layout=layout, data=np.asarray(samples, np.float32))


def _range_msg(ns, value):
    T = TYPESTORE.types
    stamp = T['builtin_interfaces/msg/Time'](sec=int(ns // 10**9), nanosec=int(ns % 10**9))
    header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='container_mouth')
    return T[RANGE_TYPE](
        header=header,
        radiation_type=0,
        field_of_view=0.0,
        min_range=0.0,
        max_range=0.5,
        range=float(value),
        variance=0.0,
    )


def write_sim_bag(path, clip, chunk=706, start_ns=1_700_000_000 * 10**9):
    """Write a sim.synth.Clip as a Jazzy MCAP bag of /audio and /sim/air_column."""
    path = Path(path)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        audio = w.add_connection('/audio', AUDIO_TYPE, typestore=TYPESTORE)
        truth = w.add_connection('/sim/air_column', RANGE_TYPE, typestore=TYPESTORE)
        for i in range(0, len(clip.audio) - chunk + 1, chunk):
            ns = start_ns + int((i + chunk) / clip.sample_rate * 1e9)
            w.write(
                audio,
                ns,
                TYPESTORE.serialize_cdr(
                    _audio_msg(clip.audio[i:i + chunk], clip.sample_rate), AUDIO_TYPE
                ),
            )
            ha = clip.air_column[i + chunk - 1] if clip.pouring[i + chunk - 1] else np.inf
            w.write(truth, ns, TYPESTORE.serialize_cdr(_range_msg(ns, ha), RANGE_TYPE))


def _open_files_for(files: int) -> None:
    """Let this process open a bag's files at once: a long recording has thousands."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = files + OPEN_FILES_SPARE
    if need <= soft:
        return
    if hard != resource.RLIM_INFINITY and need > hard:
        raise OSError(f'{files} files, and this process may open {hard} at most '
                      '(ulimit -Hn): raise it')
    resource.setrlimit(resource.RLIMIT_NOFILE, (need, hard))


class BagMessages:
    """
    A bag's messages on `topics` (None: all), in time order, read as they are taken.

    Each is (topic, msgtype, timestamp_ns, raw CDR bytes). `types` (of every
    topic taken), `counts` (messages by topic) and `count` come from the bag's
    metadata, before any message is read (a count can be wrong: a hand-edited
    metadata.yaml); a bag that cannot be read, at the start or further in, is a
    ValueError naming it.
    """

    def __init__(self, path, topics=None):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f'bag not found: {self.path}')
        try:
            self._reader = Reader(self.path)
            if self.path.is_dir():  # (rosbags opens every segment at once)
                _open_files_for(sum(1 for _ in self.path.iterdir()))
            self._reader.open()
        except Exception as exc:  # truncated, foreign, no metadata, access, a corrupt header
            raise self._unreadable(exc) from exc
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        missing = set(topics or ()) - {c.topic for c in conns}
        if missing:
            has = sorted({c.topic for c in self._reader.connections})
            self.close()
            raise ValueError(f'{self.path}: no topics {sorted(missing)}; it has {has}')
        self.types = {c.topic: c.msgtype for c in conns}
        self.counts = {t: sum(c.msgcount for c in conns if c.topic == t) for t in self.types}
        self.count = sum(self.counts.values())
        # (rosbags reads no connections as all of them)
        self._messages = self._reader.messages(connections=conns) if conns else iter(())

    def _unreadable(self, exc) -> ValueError:
        return ValueError(f'cannot read the bag {self.path}: {exc}')

    def __iter__(self):
        return self

    def __next__(self):
        try:
            c, t, raw = next(self._messages)
        except StopIteration:
            raise
        except Exception as exc:  # a corrupt record: ReaderError, or its parser's own error
            raise self._unreadable(exc) from exc
        return c.topic, c.msgtype, t, bytes(raw)

    def close(self) -> None:
        if self._reader.is_open:
            self._reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_messages(path, topics=None):
    """[(topic, msgtype, timestamp_ns, raw CDR bytes)] in time order: the whole bag."""
    with BagMessages(path, topics) as messages:
        return list(messages)


def deserialize(raw, msgtype):
    """Deserialize a message from CDR bytes; ValueError for bytes that are not one."""
    try:
        return TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception as exc:  # rosbags' SerdeError, or an overflow on garbage lengths
        raise ValueError(f'not a {msgtype} message: {type(exc).__name__}: {exc}') from exc
