# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The message contracts of DESIGN.md section 3 that need no ROS: one copy each.

The audio label carries the sample rate; REP 117 says what a reading that is
not one looks like; `unpack_audio` reads any Float32MultiArray-shaped message
(rclpy's, or a bag's through rosbags) with the checks every consumer applies.
nodes/messages.py builds and reads the ROS message types on top of these.
"""

import array
import math
import re
import signal

import numpy as np

AUDIO_LABEL = 'mono@{rate}Hz'
AUDIO_RATES = (4000, 384000)  # Hz: the rates audio messages may have, as devices run at
_AUDIO_LABEL_RE = re.compile(r'^mono@(\d+)Hz$')
SPECTROGRAM_ENCODING = '32FC1'
# REP 117: +inf = nothing detected (no pour audible), nan = the input was invalid.
NO_READING = math.inf
INVALID = math.nan
# arm_state (std_msgs/String, latched): READY, or why the arm cannot move now
# ('CONNECTING: ...', 'FAULT: ...').
ARM_READY = 'READY'

# What each topic of the graph carries (README, Topics), as rosbag2 type names: the
# recorder writes them into its bags, the offline tools read bags by them.
RECORDED_TOPICS = {
    'audio': 'std_msgs/msg/Float32MultiArray',
    'spectrogram': 'sensor_msgs/msg/Image',
    'air_column': 'sensor_msgs/msg/Range',
    'joint_states': 'sensor_msgs/msg/JointState',
    'joint_trajectory': 'trajectory_msgs/msg/JointTrajectory',
    'pour_state': 'std_msgs/msg/String',
    'pour_status': 'audio_pouring_interfaces/msg/PourState',
    'arm_state': 'std_msgs/msg/String',
    'sim/air_column': 'sensor_msgs/msg/Range',
    'sim/flow': 'std_msgs/msg/Float64',
    'sim/volume': 'std_msgs/msg/Float64',
    'sim/spilled': 'std_msgs/msg/Float64',
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',  # the controller's target, health
    'scale/weight': 'std_msgs/msg/Float32',  # grams on the scale
    'scale/wrench': 'geometry_msgs/msg/WrenchStamped',  # force.z in N, as the paper's scale
}

# Of those, the types audio_pouring_interfaces defines: rosbags learns them from its .msg files.
INTERFACE_TYPES = tuple(
    sorted({t for t in RECORDED_TOPICS.values() if t.startswith('audio_pouring_interfaces/')})
)

# `kill -USR1 <pid>` makes a node write every thread's stack (faulthandler): the graph
# runner sends it to a node that would not stop before killing it.
DUMP_STACKS_SIGNAL = signal.SIGUSR1
# mic_node's stall_timeout is at least this many block periods: under it, a stream that
# delivers would be judged stalled between two blocks and reopened
STALL_BLOCKS = 3

# |sample| above which an audio chunk is refused: float audio is in [-1, 1]; integer PCM
# sent unscaled reads 90 dB too loud (a pour heard in silence). The margin lets overs through.
MAX_SAMPLE = 2.0
# |sample| at or above which a sample counts as clipped: the input's gain is too high, and
# a clipped resonance's harmonics are the clipping's (a full-scale square wave reads a level)
CLIPPED_SAMPLE = 0.999
# a chunk this share clipped is refused: it is the clipping's sound, no longer the pour's
CLIPPED_SHARE = 0.25


class AudioMessageError(ValueError):
    """An audio message that cannot be used; the reason says why."""


def unpack_audio(msg):
    """
    Return (samples float32, rate) of a Float32MultiArray, or raise AudioMessageError.

    Any object of that shape will do: an rclpy message or a bag's, read by rosbags.
    """
    if len(msg.layout.dim) != 1:
        raise AudioMessageError(
            f'expected one layout dimension labelled like '
            f'{AUDIO_LABEL.format(rate=44100)!r}, got {len(msg.layout.dim)}'
        )
    m = _AUDIO_LABEL_RE.match(msg.layout.dim[0].label)
    if not m:
        raise AudioMessageError(
            f'layout label {msg.layout.dim[0].label!r} does not carry the '
            f'sample rate (expected e.g. {AUDIO_LABEL.format(rate=44100)!r})'
        )
    rate = int(m.group(1))
    _check_layout(rate, 1)
    samples = (
        np.frombuffer(msg.data, np.float32)
        if isinstance(msg.data, array.array)
        else np.asarray(msg.data, np.float32)
    )
    if len(samples) == 0:
        raise AudioMessageError('empty audio message')
    if len(samples) != msg.layout.dim[0].size:
        raise AudioMessageError(
            f'layout says {msg.layout.dim[0].size} samples, data has {len(samples)}'
        )
    reason = sample_refusal(samples)
    if reason:
        raise AudioMessageError(reason)
    return samples, rate


# This package's two audio messages: Float32MultiArray on `audio` (its rate in the layout
# label), and audio_pouring_interfaces/AudioChunk on `audio_chunk` (stamped with its capture)
AUDIO_FORMATS = ('float32_multiarray', 'audio_chunk')
# ... and what spectrogram_node also takes: audio_common's AudioDataStamped on `audio_stamped`
# with its AudioInfo on `audio_info`
AUDIO_INPUTS = AUDIO_FORMATS + ('audio_common',)
# audio_common's AudioInfo sample formats (GStreamer's names) that are raw PCM, as numpy
# dtypes and the full scale that maps them to [-1, 1]
AUDIO_COMMON_FORMATS = {
    'S16LE': ('<i2', 32768.0),
    'S32LE': ('<i4', 2147483648.0),
    'F32LE': ('<f4', 1.0),
}


def unpack_audio_common(data, info):
    """
    Return (mono samples float32, rate) of an audio_common AudioData's bytes, or raise.

    info: its AudioInfo (channels, sample_rate, sample_format, coding_format), or
    None before one came. Channels interleaved, as GStreamer gives them; their
    mean is the mono stream.
    """
    if info is None:
        raise AudioMessageError('no audio_info yet: its rate and format say what the bytes are')
    if info.coding_format.lower() not in ('wave', 'raw', ''):
        raise AudioMessageError(
            f'coding_format {info.coding_format!r}: only raw PCM can be read (audio_capture: '
            '-p format:=wave)'
        )
    fmt = AUDIO_COMMON_FORMATS.get(info.sample_format.upper())
    if fmt is None:
        raise AudioMessageError(
            f'sample_format {info.sample_format!r} is none of {sorted(AUDIO_COMMON_FORMATS)}'
        )
    rate, channels = int(info.sample_rate), int(info.channels)
    _check_layout(rate, channels)
    dtype, scale = fmt
    raw = bytes(data)
    frame = np.dtype(dtype).itemsize * channels
    if not raw or len(raw) % frame:
        raise AudioMessageError(
            f'{len(raw)} bytes are not whole {channels}-channel {info.sample_format} frames'
        )
    return _mono(np.frombuffer(raw, dtype).astype(np.float32) / scale, channels), rate


def unpack_audio_chunk(msg):
    """Return (mono samples float32, rate) of an AudioChunk (interleaved), or raise."""
    rate, channels = int(msg.sample_rate), int(msg.channels)
    _check_layout(rate, channels)
    samples = (
        np.frombuffer(msg.samples, np.float32)
        if isinstance(msg.samples, array.array)
        else np.asarray(msg.samples, np.float32)
    )
    if not len(samples) or len(samples) % channels:
        raise AudioMessageError(f'{len(samples)} samples are not whole {channels}-channel frames')
    return _mono(samples, channels), rate


def _check_layout(rate, channels):
    """Raise AudioMessageError unless rate is one a device runs at and channels >= 1."""
    if not AUDIO_RATES[0] <= rate <= AUDIO_RATES[1]:
        lo, hi = (r // 1000 for r in AUDIO_RATES)
        raise AudioMessageError(f'sample rate {rate} Hz is outside {lo}-{hi} kHz')
    if channels < 1:
        raise AudioMessageError(f'{channels} channels')


def _mono(interleaved, channels):
    """Return the channels' mean of interleaved samples, refused as unpack_audio refuses."""
    x = interleaved.reshape(-1, channels)
    samples = x.mean(axis=1) if channels > 1 else x[:, 0]
    reason = sample_refusal(samples)
    if reason:
        raise AudioMessageError(reason)
    return samples


def clipped_count(samples) -> int:
    """Count the samples at or beyond CLIPPED_SAMPLE (any shape)."""
    return int(np.count_nonzero(np.abs(samples) >= CLIPPED_SAMPLE))


def sample_refusal(samples) -> str:
    """
    Say why these float samples cannot be heard as audio, or ''.

    NaN or inf would leave the network's state NaN, and every reading after it;
    beyond MAX_SAMPLE it is integer PCM read as float (a pour heard in silence);
    CLIPPED_SHARE clipped, the harmonics are the clipping's (a full-scale square
    wave reads as a level that never falls).
    """
    samples = np.asarray(samples)
    bad = int(np.count_nonzero(~np.isfinite(samples)))
    if bad:
        return f'{bad} samples are NaN or inf'
    if not samples.size:
        return ''
    magnitude = np.abs(samples)
    peak = float(np.max(magnitude))
    if peak > MAX_SAMPLE:
        return (
            f'samples reach {peak:.6g}, beyond the [-1, 1] of float audio '
            '(integer PCM must be scaled: int16 / 32768)'
        )
    clipped = int(np.count_nonzero(magnitude >= CLIPPED_SAMPLE))
    if clipped >= CLIPPED_SHARE * samples.size:
        return f'{100 * clipped / samples.size:.0f} % of the samples clipped: lower the input gain'
    return ''
