# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The ROS side of the message contracts (DESIGN.md section 3): pack and read messages.

Every node packs and unpacks through these functions; the ROS-free half of the
contract (the rate label, REP 117 values, the audio checks) is core/contracts.py.
"""

import array
import importlib
import math

from audio_pouring_interfaces.msg import AudioChunk
import numpy as np
from sensor_msgs.msg import Image
from sensor_msgs.msg import JointState
from sensor_msgs.msg import Range
from std_msgs.msg import Float32MultiArray
from std_msgs.msg import MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from ..core.contracts import AUDIO_LABEL
from ..core.contracts import SPECTROGRAM_ENCODING


def message_class(type_name: str):
    """Return the rclpy class of a rosbag2 type name ('std_msgs/msg/String')."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def pack_audio(samples: np.ndarray, rate: int) -> Float32MultiArray:
    samples = np.asarray(samples, np.float32)
    msg = Float32MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(
            label=AUDIO_LABEL.format(rate=int(rate)), size=len(samples), stride=len(samples)
        )
    ]
    msg.data = array.array('f', samples.tobytes())
    return msg


def pack_audio_chunk(samples: np.ndarray, rate: int, stamp, frame_id='microphone'):
    """Return an AudioChunk of mono samples; stamp: the capture time of the first."""
    msg = AudioChunk(sample_rate=int(rate), channels=1)
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.samples = array.array('f', np.asarray(samples, np.float32).tobytes())
    return msg


def pack_spectrogram(frames_db: np.ndarray, stamp, frame_id='microphone') -> Image:
    """(n_frames, n_bins) -> Image of n_bins rows x n_frames columns, 32FC1."""
    frames_db = np.ascontiguousarray(np.asarray(frames_db, np.float32).T)
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = frames_db.shape
    msg.encoding = SPECTROGRAM_ENCODING
    msg.is_bigendian = 0
    msg.step = 4 * msg.width
    msg.data = frames_db.tobytes()
    return msg


def unpack_spectrogram(msg: Image, n_bins: int) -> np.ndarray:
    """Image -> (n_frames, n_bins) float32; ValueError if it is not our layout."""
    if msg.encoding != SPECTROGRAM_ENCODING or msg.height != n_bins:
        raise ValueError(
            f'expected a {SPECTROGRAM_ENCODING} image with {n_bins} rows, '
            f'got {msg.encoding} with {msg.height}'
        )
    data = np.frombuffer(bytes(msg.data), np.float32)
    if len(data) != msg.height * msg.width:
        raise ValueError(f'image data has {len(data)} values for {msg.height}x{msg.width}')
    if not np.isfinite(data).all():  # it would leave the network's state NaN for good
        raise ValueError('spectrogram contains NaN or inf')
    return data.reshape(msg.height, msg.width).T


def air_column_range(
    stamp, air_column_m: float, span_m, frame_id='container_mouth', variance_m2=0.0
) -> Range:
    """Return inference_node's reading as a Range; variance_m2 0.0: unknown (the message's)."""
    msg = Range()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.radiation_type = Range.ULTRASOUND  # acoustic
    msg.field_of_view = 0.0
    msg.min_range, msg.max_range = float(span_m[0]), float(span_m[1])
    msg.range = float(air_column_m)
    msg.variance = float(variance_m2)
    return msg


def reading_of(msg: Range):
    """H_a in metres, or None when the message is REP 117 'no reading'/'invalid'."""
    return msg.range if math.isfinite(msg.range) else None


def joint_state(stamp, names, status) -> JointState:
    """Return the joint_states message of an arm.ArmStatus, joints named in its order."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = list(status.positions)
    msg.velocity = list(status.velocities)
    return msg


def seconds(t) -> float:
    """Convert a builtin_interfaces Time or Duration to seconds."""
    return t.sec + 1e-9 * t.nanosec


class JointReader:
    """
    The named joints' positions and velocities out of joint_states, by name.

    Drivers order joint_states their own way (and a tf prefix renames them), so
    each message is read through its own names; the index is cached while they
    stay the same.
    """

    def __init__(self, wanted):
        self.wanted = tuple(wanted)
        self._names, self._index = None, None

    def read(self, msg: JointState):
        """Return (positions, velocities); ValueError says why a message is unusable."""
        names = tuple(msg.name)
        if names != self._names:
            try:
                index = [names.index(n) for n in self.wanted]
            except ValueError:
                raise ValueError(f'{list(names)} lacks the joints {list(self.wanted)}') from None
            self._names, self._index = names, index
        if len(msg.position) != len(names):
            raise ValueError(f'{len(msg.position)} positions for {len(names)} names')
        pos = [msg.position[i] for i in self._index]
        # velocity is optional in JointState: a driver may leave it empty
        vel = (
            [msg.velocity[i] for i in self._index]
            if len(msg.velocity) == len(names)
            else [0.0] * len(pos)
        )
        return pos, vel


def trajectory_goal(msg: JointTrajectory, names, lower, upper):
    """
    Read a joint_trajectory command: None = stop now, else (goal in `names`' order, s).

    One point is the goal, reached by its time_from_start. Several points are
    refused (ValueError), as are points without every named joint: an arm that
    went straight to the last of a planned path could leave the path. So are
    goals that are not finite or not within the joint limits `lower`..`upper`.
    """
    if not msg.points:
        return None
    if len(msg.points) > 1:
        raise ValueError(f'{len(msg.points)} points: the arm takes one, the goal')
    point = msg.points[0]
    try:
        order = [list(msg.joint_names).index(n) for n in names]
        goal = [float(point.positions[i]) for i in order]
    except (ValueError, IndexError) as exc:
        raise ValueError(f'joints do not match {list(names)} ({exc})') from None
    if not all(math.isfinite(q) for q in goal):
        raise ValueError('a goal position is not finite')
    if any(not lo <= q <= hi for q, lo, hi in zip(goal, lower, upper)):
        raise ValueError(f'goal {[round(q, 3) for q in goal]} is outside the joint limits')
    return goal, seconds(point.time_from_start)
