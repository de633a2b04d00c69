"""fake_mic_node: the liquid world and its sound.

Follows the tilt joint in joint_states, runs sim.world (source flow, transport
delay, level in the target) and renders each 16 ms block with sim.synth's
PourSynth, in real time on the node clock. Publishes `audio` like mic_node and
the truth under sim/: air_column (Range, m), flow (m^3/s), volume (m^3),
spilled (m^3).
"""
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float32MultiArray, Float64
from std_srvs.srv import Trigger

from ..config_paths import default_containers_file
from ..core.containers import load_containers
from ..messages import air_column_range, pack_audio
from ..params import FAKE_MIC
from ..sim.dataset import random_acoustics
from ..sim.synth import NOISE_KINDS, PourSynth, Room
from ..sim.world import LiquidWorld, SourceConfig
from .common import OK, RELIABLE_QOS, SENSOR_QOS, STREAM_QOS, WARN, Diagnostics, declare, run

FULL_FLOW = 30e-6  # m^3/s: the flow that sounds like the synth's "full" pour


class FakeMicNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('fake_mic_node', **node_kwargs)
        p = self.p = declare(self, FAKE_MIC)
        containers = load_containers(p['containers_file'] or default_containers_file())
        if p['container'] not in containers:
            raise ValueError(f'container {p["container"]!r} is not in the containers file '
                             f'(known: {sorted(containers)})')
        unknown = set(p['noise']) - set(NOISE_KINDS)
        if unknown:
            raise ValueError(f'unknown noise kinds {sorted(unknown)}; known: {sorted(NOISE_KINDS)}')
        self.container = containers[p['container']]
        self.world = self.new_world()
        rng = np.random.default_rng(p['seed'])
        each = -p['snr_db'] - 10 * np.log10(max(1, len(p['noise'])))
        room = Room(rt60_s=0.3, wet_db=-14.0, noise={k: each for k in p['noise']}, gain_db=p['gain_db'])
        self.rate = p['sample_rate']
        self.synth = PourSynth(self.container, random_acoustics(rng), room, self.rate, rng)
        self.tilt = 0.0
        self.joints_seen = False
        self.blocks = 0
        self.audio_pub = self.create_publisher(Float32MultiArray, 'audio', STREAM_QOS)
        self.truth_pub = self.create_publisher(Range, 'sim/air_column', RELIABLE_QOS)
        self.flow_pub = self.create_publisher(Float64, 'sim/flow', RELIABLE_QOS)
        self.volume_pub = self.create_publisher(Float64, 'sim/volume', RELIABLE_QOS)
        self.spill_pub = self.create_publisher(Float64, 'sim/spilled', RELIABLE_QOS)
        self.create_subscription(JointState, 'joint_states', self.on_joint_states, SENSOR_QOS)
        self.create_service(Trigger, 'sim/reset', self.on_reset)
        self.block_s = self.synth.hop / self.rate
        self.create_timer(self.block_s, self.on_timer)
        Diagnostics(self, self.diagnostics)

    def new_world(self) -> LiquidWorld:
        return LiquidWorld(SourceConfig(initial_volume=self.p['source_volume']), self.container,
                           self.p['initial_volume'])

    def on_reset(self, request, response):
        """Empty the target and refill the source, for the next pour."""
        self.world = self.new_world()
        response.success, response.message = True, 'world reset'
        return response

    def on_joint_states(self, msg):
        j = self.p['tilt_joint']
        if len(msg.position) > j:
            self.tilt = msg.position[j] - self.p['upright_angle']
            self.joints_seen = True

    def on_timer(self):
        self.world.advance(self.block_s, self.tilt)
        audio = self.synth.block(self.world.flow_in / FULL_FLOW, self.world.level)
        self.audio_pub.publish(pack_audio(audio, self.rate))
        stamp = self.get_clock().now().to_msg()
        self.truth_pub.publish(air_column_range(stamp, self.world.air_column, (0.0, self.container.height)))
        self.flow_pub.publish(Float64(data=self.world.flow_in))
        self.volume_pub.publish(Float64(data=self.world.target_volume))
        self.spill_pub.publish(Float64(data=self.world.spilled))
        self.blocks += 1

    def diagnostics(self):
        level = OK if self.joints_seen else WARN
        return level, 'simulating' if self.joints_seen else 'no joint_states yet', {
            'air_column_m': self.world.air_column, 'flow_m3_s': self.world.flow_in,
            'source_volume_m3': self.world.source_volume, 'spilled_m3': self.world.spilled,
            'blocks': self.blocks}


def main(args=None):
    run(FakeMicNode, args)


if __name__ == '__main__':
    main()
