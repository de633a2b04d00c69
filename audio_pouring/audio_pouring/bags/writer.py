# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
A rosbag2 (Jazzy, MCAP) writer that a SIGKILL cannot ruin.

rosbags writes a bag's metadata.yaml and the MCAP summary only when the
writer closes, so a killed recorder would leave nothing readable. Here the
messages of each `segment_s` go into their own MCAP file, closed at once, and
metadata.yaml (listing every file so far, rewritten atomically) makes the
folder one multi-file rosbag2 that rosbags and `ros2 bag` read. A kill loses
at most the open segment: `segment_s` plus the time to write it.
"""

import errno
import os
from pathlib import Path
import shutil
import tempfile

from rosbags.interfaces import Qos
from rosbags.interfaces import QosDurability
from rosbags.interfaces import QosHistory
from rosbags.interfaces import QosLiveliness
from rosbags.interfaces import QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.metadata import dump_qos_v9
import yaml

from .reader import TYPESTORE

_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)  # libyaml where PyYAML has it
_UNSET = QosTime(0, 0)  # rmw's default: no deadline, lifespan or lease
# What a latched writer (reliable, transient local, keep last 1) offers. Stored with
# its topic, `ros2 bag play` republishes the topic so, and latched readers (the
# controller's arm_state, the recorder's states) hear the replay: a bag without
# offered QoS plays back volatile, which they do not match.
LATCHED_OFFER = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    _UNSET,
    _UNSET,
    QosLiveliness.AUTOMATIC,
    _UNSET,
    False,
)


class RecordError(RuntimeError):
    """The bag cannot be written (folder, disk); the message says why."""


class SegmentedBagWriter:
    def __init__(self, path, segment_s=0.5):
        self.path = Path(path)
        self.segment_ns = int(segment_s * 1e9)
        # The bag is written under a hidden name until its first metadata.yaml: killed
        # before that, the recorder left an empty pour_* folder, which is no bag, and
        # `report pours/pour_*` stopped on it.
        self._dir = self.path.with_name(f'.{self.path.name}.partial')
        try:
            if self.path.exists():
                raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST))
            self._dir.mkdir(parents=True, exist_ok=False)
            probe = self._dir / '.writable'
            probe.write_bytes(b'')
            probe.unlink()
        except OSError as exc:
            raise RecordError(f'cannot record to {self.path}: {exc.strerror or exc}') from exc
        self.topics = {}  # topic -> msgtype
        self.offered_qos = {}  # topic -> the Qos its writers offer (none: not known)
        self.counts = {}  # topic -> messages written to closed segments
        self.files = []  # per segment file: its metadata entry
        self._pending = []  # (topic, t_ns, raw) of the open segment
        self._segment_start = None
        self.closed = False

    def add_topic(self, topic, msgtype, offered_qos=()):
        self.topics.setdefault(topic, msgtype)
        self.offered_qos.setdefault(topic, list(offered_qos))
        self.counts.setdefault(topic, 0)

    def write(self, topic, t_ns, raw: bytes):
        """Queue one serialized message; a full segment is written out."""
        if self._segment_start is None:
            self._segment_start = t_ns
        self._pending.append((topic, t_ns, bytes(raw)))
        if t_ns - self._segment_start >= self.segment_ns:
            self.flush()

    def flush(self):
        """Write the open segment as its own MCAP file and list it in metadata.yaml."""
        if not self._pending:
            return
        pending, self._pending, self._segment_start = self._pending, [], None
        pending.sort(key=lambda m: m[1])
        name = f'segment_{len(self.files):05d}'
        tmp = Path(tempfile.mkdtemp(prefix='.seg', dir=self._dir))
        try:
            with Writer(tmp / name, version=9, storage_plugin=StoragePlugin.MCAP) as w:
                conns = {
                    t: w.add_connection(
                        t,
                        self.topics[t],
                        typestore=TYPESTORE,
                        offered_qos_profiles=self.offered_qos[t],
                    )
                    for t in sorted({m[0] for m in pending})
                }
                for topic, t_ns, raw in pending:
                    w.write(conns[topic], t_ns, raw)
            os.replace(tmp / name / f'{name}.mcap', self._dir / f'{name}.mcap')
        except OSError as exc:
            raise RecordError(f'cannot write {self.path}: {exc.strerror or exc}') from exc
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        for topic, _, _ in pending:
            self.counts[topic] += 1
        self.files.append(
            {
                'path': f'{name}.mcap',
                'starting_time': {'nanoseconds_since_epoch': pending[0][1]},
                'duration': {'nanoseconds': pending[-1][1] - pending[0][1]},
                'message_count': len(pending),
            }
        )
        try:
            self._write_metadata()
            if self._dir != self.path:  # a bag from now on
                os.rename(self._dir, self.path)
                self._dir = self.path
        except OSError as exc:  # the last metadata.yaml stays: the bag opens without this file
            raise RecordError(f'cannot write {self.path}: {exc.strerror or exc}') from exc

    def _write_metadata(self):
        start = min(f['starting_time']['nanoseconds_since_epoch'] for f in self.files)
        end = max(
            f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
            for f in self.files
        )
        info = {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(self.counts.values()),
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': topic,
                        'type': msgtype,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': dump_qos_v9(self.offered_qos[topic]),
                        'type_description_hash': '',
                    },
                    'message_count': self.counts[topic],
                }
                for topic, msgtype in sorted(self.topics.items())
                if self.counts[topic]
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f['path'] for f in self.files],
            'files': self.files,
            'custom_data': None,
            'ros_distro': 'jazzy',
        }
        tmp = self._dir / '.metadata.yaml.tmp'
        # (libyaml's dumper: the list of segments grows, and PyYAML's own took 0.2 s
        # per flush at 600 of them, on the recorder's only thread)
        text = yaml.dump(
            {'rosbag2_bagfile_information': info}, Dumper=_YAML_DUMPER, sort_keys=False
        )
        tmp.write_text(text)
        os.replace(tmp, self._dir / 'metadata.yaml')  # atomic: never half a file

    def close(self):
        if not self.closed:
            self.closed = True
            self.flush()
            if not self.files:  # nothing came: no bag
                self.abandon()

    def abandon(self):
        """Give the bag up unclosed; one with no segment written yet leaves nothing behind."""
        self.closed = True
        if not self.files:
            shutil.rmtree(self._dir, ignore_errors=True)
