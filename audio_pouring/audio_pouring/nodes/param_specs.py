# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Every node's parameters, declared once: name, default, description, range.

Nodes declare from these tables, validate against them, and the README's
parameter tables and config/*.yaml are generated from them (`python -m
tools.params_docs --write`). ROS-free, so that the tools read it without DDS.
Long because it is data: a row per parameter of nine nodes.
"""

from dataclasses import dataclass
from typing import Any
from typing import Optional

from ..arm import Upright
from ..arm.sim_arm import ArmLimits
from ..core import ur5
from ..core.contracts import AUDIO_FORMATS
from ..core.contracts import AUDIO_INPUTS
from ..core.contracts import AUDIO_RATES
from ..core.contracts import STALL_BLOCKS
from ..core.control import CONTROL_RATE_HZ
from ..core.control import HEARD_GAP_S
from ..core.control import PourConfig
from ..core.fusion import REAL_TRACKER_WEIGHT
from ..core.spikes import SPIKE_THRESHOLD_MM
from ..core.stop_lead import MAX_STOP_LEAD_S
from ..core.stop_lead import PRIOR_RATE
from ..core.targets import MIN_AIR_COLUMN_M
from ..core.trajectory_controller import ARM_DRIVERS
from ..core.trajectory_controller import GOAL_HORIZON_PERIODS

_POUR = PourConfig()
# a scale read less often than this says nothing within a pour (and 1 / rate overflows a timer)
MIN_SCALE_RATE = 0.1
_ARM = ArmLimits()


@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    description: str
    range: Optional[tuple] = None  # noqa: A003 (min, max), as ROS descriptors name it
    read_only: bool = False


_LOSSLESS = Param(
    'lossless',
    False,
    'reliable QoS on the input and output streams instead of best effort: nothing is '
    'dropped, a slow consumer slows the stream (for bag replays in tests); set it at both '
    'ends of a stream, as a lossless input hears no best-effort publisher',
    read_only=True,
)

SPECTROGRAM = (
    _LOSSLESS,
    Param(
        'expected_sample_rate',
        0,
        f'refuse audio at any other rate (Hz, {AUDIO_RATES[0]}-{AUDIO_RATES[1]}); 0 accepts '
        'any rate and resamples it',
        (0, AUDIO_RATES[1]),
    ),
    Param(
        'check_rate',
        True,
        'refuse audio whose samples come faster or slower than its rate label by half '
        '(interleaved stereo sent as mono hears every sound an octave low), or as fast as '
        'a device rate above it (48 kHz labelled 44.1 kHz hears every sound 8 % low: the air '
        'column reads long; a stream losing audio only comes slower); false for a bag '
        'replayed faster than real time',
        read_only=True,
    ),
    Param('frame_id', 'microphone', 'frame_id of the spectrogram header'),
    Param(
        'audio_input',
        AUDIO_INPUTS[0],
        f'{AUDIO_INPUTS[0]!r}: Float32MultiArray on `audio` (mic_node, fake_mic_node, '
        f'bag_replay_node); {AUDIO_INPUTS[1]!r}: AudioChunk on `audio_chunk` (mic_node '
        f'with audio_output {AUDIO_INPUTS[1]!r}), its frames stamped from its capture time; '
        f"{AUDIO_INPUTS[2]!r}: audio_common's AudioDataStamped on `audio_stamped` and "
        'AudioInfo on `audio_info` (audio_capture_node, format wave)',
        read_only=True,
    ),
)

INFERENCE = (
    _LOSSLESS,
    Param('model_path', '', 'model file (.pt); empty: the shipped PouringNet', read_only=True),
    Param(
        'container',
        '',
        'target container profile from containers_file: tells the model the '
        'mouth radius; empty: unknown (less accurate). pour_controller_node sets its own at '
        'each start; refused while pour_state is POURING or STOPPING',
    ),
    Param(
        'containers_file', '', 'container profiles YAML; empty: the shipped one', read_only=True
    ),
    Param(
        'tracker_weight',
        0.0,
        "share of the resonance tracker's reading in air_column, the network's the rest; "
        'needs `container` (the tracker is told its height and taper; a container with a '
        'neck is read by the network alone); 0: the network alone, as the simulator is heard '
        f'best; {REAL_TRACKER_WEIGHT} on real audio; to or from 0 refused while a pour runs',
        (0.0, 1.0),
    ),
    Param('frame_id', 'container_mouth', 'frame_id of the air_column Range'),
    Param(
        'spike_threshold',
        SPIKE_THRESHOLD_MM / 1000.0,
        'a reading further than this (m) from the median of it and the two before it '
        'is published as that median (the level cannot move that far in a frame); '
        '0 publishes every reading as the network gives it',
        (0.0, 0.05),
    ),
)

# The arm's joints, as joint_states and joint_trajectory name them: the controller
# and the arm nodes must agree.
_JOINT_NAMES = Param(
    'joint_names',
    list(ur5.JOINTS),
    'joint names in UR5 order, as joint_states and joint_trajectory carry them',
    read_only=True,
)

CONTROLLER = (
    Param(
        'target_air_column',
        _POUR.target_air_column,
        'stop when the air column H_a reaches '
        'this (m); checked against the model span and the container height',
        (0.0, 0.5),
    ),
    Param(
        'target_volume',
        0.0,
        'stop when the target holds this much (mL), through the container profile; '
        'when > 0 it is used instead of target_air_column; 0: unset',
        (0.0, 10000.0),
    ),
    Param(
        'min_air_column',
        MIN_AIR_COLUMN_M,
        'a target (either kind) closer to the brim than this H_a (m) is refused: what lands '
        'after the stop must not spill',
        (0.005, 0.1),
    ),
    Param(
        'container',
        '',
        'target container profile from containers_file; empty: none '
        '(the target is checked against the model span only)',
    ),
    Param(
        'containers_file',
        '',
        'container profiles YAML; empty: the shipped config/containers.yaml',
        read_only=True,
    ),
    Param(
        'model_path',
        '',
        'model whose span bounds the target; empty: the shipped one',
        read_only=True,
    ),
    _JOINT_NAMES,
    Param(
        'start_pose',
        list(_POUR.start_pose),
        'joint positions (rad) the pour starts from and returns to; `start` is refused while '
        "the arm is further than position_tolerance from it. The tilt joint's angle cannot "
        "change at run time: it is the arm node's upright_position, read-only there",
    ),
    Param(
        'position_tolerance',
        _POUR.position_tolerance,
        'how close every joint must be to start_pose for `start`, and to count as back '
        'there after a pour (rad)',
        (0.001, 0.05),
    ),
    Param(
        'tilt_joint',
        _POUR.tilt_joint,
        "index into joint_names of the joint that tilts the source: the arm node's "
        'upright_joint',
        (0, 5),
        read_only=True,
    ),
    Param(
        'max_tilt',
        _POUR.max_tilt,
        'tilt beyond the start pose at which the tilt ends (rad)',
        (0.05, 3.0),
    ),
    Param(
        'tilt_speed',
        _POUR.tilt_speed,
        'tilt speed while pouring (rad/s); faster, the flow outruns the stop (docs/decisions.md)',
        (0.005, 0.1),
    ),
    Param(
        'approach_time',
        _POUR.approach_time,
        'slow the tilt to approach_speed for the rest of the pour once the stop is due '
        'this soon at the measured H_a rate (s); 0: never',
        (0.0, 30.0),
    ),
    Param(
        'approach_speed',
        _POUR.approach_speed,
        'tilt speed once the stop is near, never above tilt_speed (rad/s)',
        (0.001, 1.0),
    ),
    Param(
        'approach_rate',
        _POUR.approach_rate,
        'once the stop is near, slow the tilt further while H_a falls faster than this, by '
        'this over the fall rate, to a tenth of approach_speed at the least (m/s); 0: never',
        (0.0, 1.0),
    ),
    Param(
        'approach_flow',
        _POUR.approach_flow,
        'once the stop is near, slow the tilt further while the flow into the container is '
        'above this, by this over the flow (mL/s): the H_a rate times the surface of the '
        'liquid, so it needs `container`; 0: never',
        (0.0, 1000.0),
    ),
    Param('return_speed', _POUR.return_speed, 'speed back to the start pose (rad/s)', (0.05, 3.0)),
    Param(
        'perception_timeout',
        _POUR.perception_timeout,
        'abort when no air_column arrives for ' 'this long during a pour (s)',
        (0.02, 5.0),
    ),
    Param(
        'joint_state_timeout',
        _POUR.joint_state_timeout,
        'abort when joint_states stop for ' 'this long (s)',
        (0.01, 5.0),
    ),
    Param(
        'max_pour_duration',
        _POUR.max_pour_duration,
        'abort a pour that runs longer (s)',
        (1.0, 600.0),
    ),
    Param(
        'hear_timeout',
        _POUR.hear_timeout,
        'abort when no pour is heard this long after start (s)',
        (0.5, 600.0),
    ),
    Param(
        'no_reading_timeout',
        _POUR.no_reading_timeout,
        'abort when the pour, once heard, gives ' 'no reading for this long (s)',
        (0.02, 10.0),
    ),
    Param(
        'stop_compensation',
        _POUR.stop_compensation,
        'stop early by the measured H_a rate x (age of the last reading + stop_lead_time) '
        'so the final H_a lands on the target',
    ),
    Param(
        'stop_lead_time',
        _POUR.stop_lead_time,
        'how long the container keeps filling after the stop command (s)',
        (0.0, 3.0),
    ),
    Param(
        'adapt_stop_lead',
        _POUR.adapt_stop_lead,
        'learn stop_lead_time from each pour that ends DONE (the level heard after the '
        'stop, once its stream has ended, against the reading and rate at the stop, weighed '
        f'by that rate squared, with stop_lead_time kept in the fit as a pour at '
        f'{PRIOR_RATE * 1e3:g} mm/s; a lead beyond 0-{MAX_STOP_LEAD_S:g} s is a misheard '
        'level, not learned); setting stop_lead_time, even to its value, restarts it',
    ),
    Param('rate_window', _POUR.rate_window, 'readings used for the H_a rate (s)', (0.05, 5.0)),
    Param(
        'lock_on_time',
        _POUR.lock_on_time,
        'the pour counts as heard once readings have come this long without a break of '
        f'{HEARD_GAP_S:g} s; these first readings are not used to stop (s; under '
        'hear_timeout)',
        (0.0, 5.0),
    ),
    Param(
        'control_rate',
        CONTROL_RATE_HZ,
        'command/heartbeat rate (Hz)',
        (10.0, 500.0),
        read_only=True,
    ),
    Param(
        'arm_driver',
        ARM_DRIVERS[0],
        f'what takes joint_trajectory: {ARM_DRIVERS[0]!r} (fake_arm_node, ur5_arm_node: an '
        f'empty trajectory stops, the arm has a deadman) or {ARM_DRIVERS[1]!r} (the UR ROS 2 '
        "driver's scaled_joint_trajectory_controller, which refuses an empty trajectory and "
        'has no deadman: a stop holds where the arm is, and no goal is sent further ahead '
        'than goal_horizon)',
        read_only=True,
    ),
    Param(
        'goal_horizon',
        0.2,
        f'with arm_driver {ARM_DRIVERS[1]!r}: the longest a goal is sent ahead (s), so how long '
        f'the arm runs on if this node dies (at least {GOAL_HORIZON_PERIODS} control periods)',
        (0.02, 2.0),
        read_only=True,
    ),
)

# The arm interface: fake_arm_node and ur5_arm_node take the same commands. Its limits
# and speed caps are read-only: any node on the domain may call SetParameters.
_ACCELERATION = Param(
    'acceleration',
    _ARM.acceleration,
    'joint acceleration while following goals (rad/s^2)',
    (0.1, 40.0),
    read_only=True,
)
_STOP_DECELERATION = Param(
    'stop_deceleration',
    _ARM.stop_deceleration,
    'deceleration of a stop (rad/s^2)',
    (0.1, 40.0),
    read_only=True,
)
_DEADMAN = Param(
    'deadman_timeout',
    _ARM.deadman_timeout,
    'stop when no command arrives for this long while moving (s)',
    (0.01, 5.0),
    read_only=True,
)

# ur_rtde's moveJ refuses more than 3.14 rad/s (ValueError)
_MAX_SPEED = Param(
    'max_speed', 1.0, 'joint speed cap for every move (rad/s)', (0.01, 3.14), read_only=True
)
_LOWER_LIMITS = Param(
    'lower_limits',
    list(_ARM.lower),
    'lowest joint positions a goal may have (rad); a goal outside is refused',
    read_only=True,
)
_UPPER_LIMITS = Param(
    'upper_limits',
    list(_ARM.upper),
    'highest joint positions a goal may have (rad); a goal outside is refused',
    read_only=True,
)

_UP = Upright()
_UPRIGHT = (
    Param(
        'upright_joint',
        _UP.joint,
        "index into joint_names of the joint that tilts the source: the controller's tilt_joint",
        (0, 5),
        read_only=True,
    ),
    Param(
        'upright_position',
        _UP.position,
        "rad of that joint where the source does not pour: start_pose's. Once commanded, the "
        'arm turns that joint back there by itself when no command has come for '
        'deadman_timeout (an arm stopped tilted keeps pouring)',
        (-ur5.JOINT_RANGE, ur5.JOINT_RANGE),
        read_only=True,
    ),
    Param(
        'upright_speed',
        _UP.speed,
        'the speed of that return upright (rad/s)',
        (0.05, 1.0),
        read_only=True,
    ),
)

FAKE_ARM = (
    _JOINT_NAMES,
    Param(
        'initial_positions',
        list(_POUR.start_pose),
        'joint positions at start (rad)',
        read_only=True,
    ),
    _ACCELERATION,
    _STOP_DECELERATION,
    _DEADMAN,
    _MAX_SPEED,
    _LOWER_LIMITS,
    _UPPER_LIMITS,
    *_UPRIGHT,
    Param(
        'trajectory_controller',
        False,
        "behave as ros2_control's joint trajectory controller (the UR ROS 2 driver's): an "
        'empty trajectory is refused and ignored, no deadman, no return upright; for '
        "pour_controller_node's arm_driver ur_driver",
        read_only=True,
    ),
    Param(
        'publish_rate',
        250.0,
        'joint_states rate and simulation step (Hz)',
        (125.0, 1000.0),
        read_only=True,
    ),
)

UR5_ARM = (
    Param('robot_ip', '', 'IP address of the UR controller', read_only=True),
    _JOINT_NAMES,
    _ACCELERATION,
    _STOP_DECELERATION,
    _DEADMAN,
    _MAX_SPEED,
    Param(
        'move_horizon',
        0.5,
        'the robot is never sent further ahead than this much travel time (s): a UR '
        'finishes a move even when the link is lost',
        (0.05, 10.0),
    ),
    _LOWER_LIMITS,
    _UPPER_LIMITS,
    *_UPRIGHT,
    Param(
        'rtde_frequency',
        0.0,
        'RTDE update rate (Hz); 0: what the controller supports, as ur_rtde reads it from '
        'its version (500 for e-Series, 125 for CB3)',
        (0.0, 500.0),
        read_only=True,
    ),
    Param('publish_rate', 250.0, 'joint_states rate (Hz)', (125.0, 500.0), read_only=True),
    Param(
        'link_timeout',
        0.06,
        'fault when the robot clock has not advanced for this long (s)',
        (0.01, 2.0),
        read_only=True,
    ),
    Param(
        'connect_timeout',
        5.0,
        'give up a connection attempt that has not completed after this long (s)',
        (0.5, 300.0),
        read_only=True,
    ),
    Param(
        'retry_max_interval',
        10.0,
        'longest wait between connection attempts (s; the wait doubles from 0.5 s)',
        (0.5, 300.0),
        read_only=True,
    ),
)

FAKE_MIC = (
    _LOSSLESS,
    Param('sample_rate', 44100, 'audio sample rate (Hz)', (8000, 192000), read_only=True),
    Param('container', 'glass', 'target container profile from containers_file', read_only=True),
    Param(
        'containers_file', '', 'container profiles YAML; empty: the shipped one', read_only=True
    ),
    Param(
        'initial_volume', 0.0, 'liquid already in the target (m^3)', (0.0, 0.01), read_only=True
    ),
    Param(
        'source_volume',
        450e-6,
        'liquid in the source container (m^3)',
        (1e-6, 0.01),
        read_only=True,
    ),
    _JOINT_NAMES,
    Param(
        'tilt_joint',
        _POUR.tilt_joint,
        'index into joint_names of the joint that tilts the source',
        (0, 5),
        read_only=True,
    ),
    Param(
        'upright_angle',
        0.0,
        'tilt joint angle at which the source is upright (rad)',
        (-ur5.JOINT_RANGE, ur5.JOINT_RANGE),
        read_only=True,
    ),
    Param(
        'noise', ['fan', 'hum'], 'background noises: fan, hum, broadband, speech', read_only=True
    ),
    Param(
        'snr_db',
        30.0,
        'pour (at full flow) to total background level (dB)',
        (-20.0, 100.0),
        read_only=True,
    ),
    Param(
        'gain_db',
        -30.0,
        'pour level at the ADC (dBFS rms at full flow)',
        (-90.0, 0.0),
        read_only=True,
    ),
    Param(
        'scale_rate',
        1.0,
        'a kitchen scale under the target: scale/weight (grams of liquid) at this rate '
        f'(Hz, at least {MIN_SCALE_RATE:g}; the paper used 1 Hz); 0: no scale',
        (0.0, 100.0),
        read_only=True,
    ),
    Param(
        'scale_noise_g',
        1.0,
        'noise of the scale, standard deviation (g)',
        (0.0, 100.0),
        read_only=True,
    ),
    Param(
        'drip_rate',
        0.0,
        'drops per second as the stream of a pour ends (a dribbling end, as in the '
        'training clips: sim/dataset.py RANGES); 0: a clean end',
        (0.0, 50.0),
        read_only=True,
    ),
    Param(
        'drip_decay',
        0.5,
        'e-folding time of the drip rate (s)',
        (0.05, 5.0),
        read_only=True,
    ),
    Param(
        'seed',
        0,
        'random seed of the sound (deterministic by seed)',
        (0, 2**31 - 1),
        read_only=True,
    ),
)

MIC = (
    Param(
        'device',
        '',
        'input device: a PortAudio index or a name substring (e.g. "pulse"); '
        'empty: the system default',
        read_only=True,
    ),
    Param('sample_rate', 44100, 'capture sample rate (Hz)', (8000, 192000), read_only=True),
    Param('channels', 1, 'channels to open', (1, 32), read_only=True),
    Param(
        'channel',
        -1,
        'channel to publish (0-based); -1: the mean of all (downmix)',
        (-1, 31),
        read_only=True,
    ),
    Param(
        'block_size',
        512,
        'frames per PortAudio block and audio message',
        (32, 16384),
        read_only=True,
    ),
    Param(
        'max_latency',
        0.25,
        'audio that reaches the node later than this is dropped and counted as lost time (s)',
        (0.01, 5.0),
        read_only=True,
    ),
    Param(
        'stall_timeout',
        2.0,
        'an open stream that delivers nothing this long is reopened (s; at least '
        f'{STALL_BLOCKS} blocks)',
        (0.1, 60.0),
        read_only=True,
    ),
    Param(
        'retry_max_interval',
        10.0,
        'longest wait between attempts to open the device (s; the wait doubles from 0.5 s)',
        (0.5, 300.0),
        read_only=True,
    ),
    Param(
        'audio_output',
        AUDIO_FORMATS[0],
        f'{AUDIO_FORMATS[0]!r}: Float32MultiArray on `audio`, as fake_mic_node; '
        f'{AUDIO_FORMATS[1]!r}: AudioChunk on `audio_chunk`, stamped with the capture time '
        "of its first sample (spectrogram_node's audio_input to match)",
        read_only=True,
    ),
    Param('frame_id', 'microphone', 'frame_id of the audio_chunk headers'),
    _LOSSLESS,
)

RECORDER = (
    Param(
        'folder',
        'pours',
        'where each pour gets its own bag, pour_<date>_<time>_<n> (relative: to the '
        'working directory)',
        read_only=True,
    ),
    Param(
        'topics',
        [
            'audio',
            'air_column',
            'joint_states',
            'pour_state',
            'pour_status',
            'arm_state',
            'sim/air_column',
            'sim/flow',
            'sim/volume',
            'scale/weight',
            'scale/wrench',
            'diagnostics',
        ],
        'topics to record when they exist (types: README, Topics); audio or /audio alike',
        read_only=True,
    ),
    Param(
        'segment_s',
        0.5,
        'the bag is written in files of this long: a killed recorder loses at most the open '
        'one and the one being written (s)',
        (0.05, 10.0),
        read_only=True,
    ),
    Param(
        'tail_s',
        1.5,
        'keep recording this long after DONE or ABORTED: the last drops land (s)',
        (0.0, 30.0),
        read_only=True,
    ),
    Param(
        'max_bag_s',
        300.0,
        'a bag is closed after this long even without DONE or ABORTED (a controller that '
        'died mid-pour), so that it stays small enough to open; keep it above the '
        "controller's max_pour_duration and its return (s)",
        (1.0, 3600.0),
        read_only=True,
    ),
)

REPLAY = (
    Param('bag', '', 'path of a Jazzy rosbag2 (MCAP or sqlite3) to replay', read_only=True),
    Param(
        'wait_for_subscribers',
        True,
        'start only when every replayed topic has min_subscribers subscribers',
        read_only=True,
    ),
    Param(
        'min_subscribers',
        1,
        'with wait_for_subscribers: how many each topic needs before the replay starts (a '
        'subscriber found later misses the start: count every node that hears the replay)',
        (1, 64),
        read_only=True,
    ),
    Param(
        'topics',
        ['/audio'],
        'topics to replay (recorded names, audio or /audio alike; remap to publish elsewhere)',
        read_only=True,
    ),
    Param(
        'rate',
        1.0,
        'playback speed: 1.0 real time, 10.0 ten times faster',
        (0.01, 100.0),
        read_only=True,
    ),
)

NODES = {
    'spectrogram_node': SPECTROGRAM,
    'inference_node': INFERENCE,
    'pour_controller_node': CONTROLLER,
    'fake_arm_node': FAKE_ARM,
    'ur5_arm_node': UR5_ARM,
    'fake_mic_node': FAKE_MIC,
    'mic_node': MIC,
    'bag_replay_node': REPLAY,
    'pour_recorder_node': RECORDER,
}
