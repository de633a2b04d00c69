# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
fake_mic_node: the liquid world and its sound.

Follows the tilt joint in joint_states (by name) and steps a
sim.scene.PouringScene (the liquid world: source flow, transport delay, level
in the target; and its sound) in real time on the node clock, a timer tick per
block. Publishes `audio` like
mic_node and the truth under sim/: air_column (Range, m), flow (m^3/s), volume
(m^3), spilled (m^3); and, like a kitchen scale under the target, scale/weight
(grams, noisy, at scale_rate). With drip_rate set, each pour's stream ends in
drops, as the training clips' dribbling ends do.

The world keeps to the node clock when the process is starved (rcl skips
missed timer periods, so one block per tick would slow the world down against
the arm): a late tick renders the blocks it owes (PouringScene.run_until),
up to 64 ms of them; the world runs on past that, and the sound it lost shows
in /diagnostics.
"""

import math

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from sensor_msgs.msg import Range
from std_msgs.msg import Float32
from std_msgs.msg import Float32MultiArray
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from .common import declare
from .common import Diagnostics
from .common import joint_names_reason
from .common import OK
from .common import RELIABLE_QOS
from .common import run
from .common import SENSOR_QOS
from .common import stream_qos
from .common import WARN
from .messages import air_column_range
from .messages import JointReader
from .messages import pack_audio
from .param_specs import FAKE_MIC
from .param_specs import MIN_SCALE_RATE
from ..core.containers import load_containers
from ..core.containers import unknown_container
from ..resources import default_containers_file
from ..sim.scene import PouringScene
from ..sim.world import SourceConfig


class FakeMicNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('fake_mic_node', **node_kwargs)
        p = self.p = declare(self, FAKE_MIC)
        containers = load_containers(p['containers_file'] or default_containers_file())
        reason = unknown_container(containers, p['container'])
        if reason:
            raise ValueError(reason)
        self.container = containers[p['container']]
        self.rate = p['sample_rate']
        self.scene = PouringScene(
            self.container,
            source=SourceConfig(initial_volume=p['source_volume']),
            initial_volume=p['initial_volume'],
            noise=tuple(p['noise']),
            snr_db=p['snr_db'],
            gain_db=p['gain_db'],
            sample_rate=self.rate,
            seed=p['seed'],
            drip_rate_hz=p['drip_rate'],
            drip_decay_s=p['drip_decay'],
        )
        if 0.0 < p['scale_rate'] < MIN_SCALE_RATE:
            raise ValueError(f'scale_rate {p["scale_rate"]:g} Hz: 0 (no scale) or at least '
                             f'{MIN_SCALE_RATE:g} Hz')
        reason = joint_names_reason(p['joint_names'])
        if reason:
            raise ValueError(reason)
        self.tilt_reader = JointReader([p['joint_names'][p['tilt_joint']]])
        self.tilt = 0.0
        self.joints_seen = False
        self.bad_joint_states = 0
        self.blocks = 0
        self.audio_pub = self.create_publisher(
            Float32MultiArray, 'audio', stream_qos(p['lossless'])
        )
        self.truth_pub = self.create_publisher(Range, 'sim/air_column', RELIABLE_QOS)
        self.flow_pub = self.create_publisher(Float64, 'sim/flow', RELIABLE_QOS)
        self.volume_pub = self.create_publisher(Float64, 'sim/volume', RELIABLE_QOS)
        self.spill_pub = self.create_publisher(Float64, 'sim/spilled', RELIABLE_QOS)
        self.create_subscription(JointState, 'joint_states', self.on_joint_states, SENSOR_QOS)
        self.create_service(Trigger, 'sim/reset', self.on_reset)
        if p['scale_rate'] > 0:
            self.scale_pub = self.create_publisher(Float32, 'scale/weight', RELIABLE_QOS)
            self.scale_rng = np.random.default_rng(p['seed'] + 1)
            self.create_timer(1.0 / p['scale_rate'], self.on_scale)
        self.create_timer(self.scene.block_s, self.on_timer)
        Diagnostics(self, self.diagnostics, hardware_fn=lambda: 'simulated microphone')

    def on_reset(self, request, response):
        """Empty the target and refill the source, for the next pour."""
        self.scene.reset()
        response.success, response.message = True, 'world reset'
        return response

    def on_joint_states(self, msg):
        try:
            (angle,), _ = self.tilt_reader.read(msg)
            if not math.isfinite(angle):
                raise ValueError(f'a tilt of {angle}')
        except ValueError as exc:  # the world keeps the last good tilt
            self.bad_joint_states += 1
            self.get_logger().error(f'joint_states dropped: {exc}', throttle_duration_sec=5.0)
            return
        self.tilt = angle - self.p['upright_angle']
        self.joints_seen = True

    def on_scale(self):
        """Publish the weight of liquid in the target (water: 1 g/mL), as a noisy scale."""
        grams = self.scene.world.target_volume * 1e6
        noise = self.scale_rng.normal(0.0, self.p['scale_noise_g'])
        self.scale_pub.publish(Float32(data=float(grams + noise)))

    def on_timer(self):
        now = self.get_clock().now().nanoseconds * 1e-9
        blocks = self.scene.run_until(now, self.tilt)
        if not blocks:
            return
        for audio in blocks:
            self.audio_pub.publish(pack_audio(audio, self.rate))
        self.blocks += len(blocks)
        world = self.scene.world
        stamp = self.get_clock().now().to_msg()
        self.truth_pub.publish(
            air_column_range(stamp, world.air_column, (0.0, self.container.height))
        )
        self.flow_pub.publish(Float64(data=world.flow_in))
        self.volume_pub.publish(Float64(data=world.target_volume))
        self.spill_pub.publish(Float64(data=world.spilled))

    def diagnostics(self):
        w = self.scene.world
        if not self.joints_seen:
            level, message = WARN, 'no joint_states yet'
        elif self.scene.lost_s:
            level, message = WARN, 'simulating; the process fell behind and audio was lost'
        else:
            level, message = OK, 'simulating'
        return (
            level,
            message,
            {
                'air_column_m': w.air_column,
                'flow_m3_s': w.flow_in,
                'source_volume_m3': w.source_volume,
                'spilled_m3': w.spilled,
                'blocks': self.blocks,
                'bad_joint_states': self.bad_joint_states,
                'late_blocks': self.scene.late_blocks,
                'lost_time_s': self.scene.lost_s,
            },
        )


def main(args=None):
    run(FakeMicNode, args)


if __name__ == '__main__':
    main()
