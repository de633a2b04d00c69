# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
pour_controller_node: tilts the source, stops when H_a reaches the target.

A thin adapter over core.control.PourController: parameters become a
PourConfig, messages become times and numbers, the commands it returns become
JointTrajectory messages (an empty one = stop). Its state goes out as text on
`pour_state` and typed on `pour_status` (audio_pouring_interfaces/PourState).
The `~/pour` action (audio_pouring_interfaces/Pour) runs a pour to the goal's
target, with its state and reading as feedback; cancelling it aborts.
Services: `~/start`, `~/abort`, `~/recover` (back to start_pose from where the
arm rests, slowly). At each start it sets inference_node's `container` to its
own, when it names one, and calls `inference_node/reset` (remap both for an
inference node named otherwise). The stop decision runs in the
air_column callback itself, so a stop leaves within the callback that saw the
reading; the timer keeps the heartbeat and the timeouts going.
"""

import dataclasses
import math
import time

from audio_pouring_interfaces.action import Pour
from audio_pouring_interfaces.msg import PourState as PourStateMsg
from builtin_interfaces.msg import Duration as DurationMsg
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionServer
from rclpy.action import CancelResponse
from rclpy.action import GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from sensor_msgs.msg import JointState
from sensor_msgs.msg import Range
from std_msgs.msg import Bool
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

from .common import declare
from .common import Diagnostics
from .common import ERROR
from .common import joint_names_reason
from .common import LATCHED_QOS
from .common import OK
from .common import on_set
from .common import RELIABLE_QOS
from .common import run
from .common import SENSOR_QOS
from .common import WARN
from .messages import JointReader
from .messages import reading_of
from .messages import seconds
from .param_specs import CONTROLLER
from ..core import ur5
from ..core.containers import load_containers
from ..core.containers import unknown_container
from ..core.contracts import ARM_READY
from ..core.control import Move
from ..core.control import PourConfig
from ..core.control import PourController
from ..core.control import PourError
from ..core.control import PourState
from ..core.model_config import read_model_config
from ..core.targets import resolve_target
from ..core.trajectory_controller import ARM_DRIVERS
from ..core.trajectory_controller import driver_fault
from ..core.trajectory_controller import GOAL_HORIZON_PERIODS
from ..core.trajectory_controller import PROGRAM_RUNNING_TOPIC
from ..core.trajectory_controller import tick_for_trajectory_controller
from ..resources import default_containers_file
from ..resources import default_model_path

CONFIG_FIELDS = {f.name for f in dataclasses.fields(PourConfig)}
RUNNING = (PourState.POURING, PourState.STOPPING, PourState.RETURNING)
FEEDBACK_PERIOD_S = 0.1  # a Pour goal's feedback: the state and reading, ten times a second
# A goal sent just after bring-up waits this long (s) for the graph, rather than aborting at
# once: inference_node's reset service is discovered, and the first joint_states and air_column
# come, a second or so after the node starts
GRAPH_WAIT_S = 5.0
# inference_node answers a parameter set within milliseconds; past this it is taken for hung
TELL_INFERENCE_WAIT_S = 2.0


class PourControllerNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('pour_controller_node', **node_kwargs)
        self.p = declare(self, CONTROLLER)
        self.span_m = read_model_config(self.p['model_path'] or default_model_path()).span_m
        self.containers = load_containers(self.p['containers_file'] or default_containers_file())
        reason = self.validate(self.p)
        if reason:
            raise ValueError(reason)  # at start-up a bad value is fatal and says why
        self.ctl = PourController(self.pour_config(self.p))
        on_set(self, self.validate_update, self.apply_update)
        self.joints = JointReader(self.p['joint_names'])
        self.bad_joint_states = 0  # without a position for each name, or without our joints
        self.reported = None  # the last pour result whose settling was logged
        self.traj_pub = self.create_publisher(JointTrajectory, 'joint_trajectory', RELIABLE_QOS)
        self.state_pub = self.create_publisher(String, 'pour_state', LATCHED_QOS)
        self.status_pub = self.create_publisher(PourStateMsg, 'pour_status', LATCHED_QOS)
        self.create_subscription(Range, 'air_column', self.on_air_column, RELIABLE_QOS)
        self.create_subscription(JointState, 'joint_states', self.on_joint_states, SENSOR_QOS)
        if self.p['arm_driver'] == ARM_DRIVERS[1]:
            self.ctl.on_arm_state(driver_fault(None))  # not ready until the driver says so
            self.create_subscription(
                Bool, PROGRAM_RUNNING_TOPIC, self.on_program_running, LATCHED_QOS
            )
        else:
            self.create_subscription(String, 'arm_state', self.on_arm_state, LATCHED_QOS)
        # node-private, as a namespaced graph expects; inference_node's beside it
        # `~/start` waits for inference_node's reply (tell_inference): in the default group it
        # would hold off the control timer and the readings meanwhile, and the reply and the
        # wait's own timer, in that group too, would never run
        self.waiting = ReentrantCallbackGroup()
        self.create_service(Trigger, '~/start', self.on_start, callback_group=self.waiting)
        self.create_service(Trigger, '~/abort', self.on_abort)
        self.create_service(Trigger, '~/recover', self.on_recover)
        self.reset_client = self.create_client(Trigger, 'inference_node/reset')
        # the tracker and the network read for the container poured into: one told another
        # hears the wrong resonance and mouth, and stops off the target
        self.inference_params = self.create_client(
            SetParameters, 'inference_node/set_parameters', callback_group=self.waiting
        )
        self.goal = None  # the Pour goal under way, if the pour came as one
        self.goal_ended = None  # its Future, done when the pour is DONE or ABORTED
        # what is starting (a Pour goal, from acceptance to result; a start, until it answers):
        # one waiting on the graph has not started yet, and a second one then would set the
        # first one's target
        self.claimed = None
        self.start_aborted = None  # why the claimed start, not begun yet, must not begin
        ActionServer(
            self, Pour, '~/pour', self.execute_pour, goal_callback=self.on_pour_goal,
            handle_accepted_callback=self.on_pour_accepted, cancel_callback=self.on_pour_cancel,
        )
        self.create_timer(1.0 / self.p['control_rate'], self.on_timer)
        Diagnostics(self, self.diagnostics)
        self.published_state = None
        self.publish_state()

    # --- parameters -------------------------------------------------------
    def validate(self, values) -> str:
        name = values['container']
        reason = unknown_container(self.containers, name) if name else None
        if reason:
            return reason
        _, reason = self.target(values)
        if reason:
            return reason
        if values['arm_driver'] not in ARM_DRIVERS:
            return f'arm_driver {values["arm_driver"]!r} is none of {ARM_DRIVERS}'
        if values['lock_on_time'] >= values['hear_timeout']:
            # (the pour counts as heard only after lock_on_time: every pour would abort)
            return (
                f'lock_on_time {values["lock_on_time"]:g} s must be under hear_timeout '
                f'{values["hear_timeout"]:g} s'
            )
        period = 1.0 / values['control_rate']
        if values['goal_horizon'] < GOAL_HORIZON_PERIODS * period:
            return (
                f'goal_horizon {values["goal_horizon"]:g} s must be at least '
                f'{GOAL_HORIZON_PERIODS} control periods ({GOAL_HORIZON_PERIODS * period:g} s '
                f'at control_rate {values["control_rate"]:g} Hz)'
            )
        reason = joint_names_reason(values['joint_names'])
        if reason:
            return reason
        pose = values['start_pose']
        if len(pose) != len(ur5.JOINTS):
            return f'start_pose needs {len(ur5.JOINTS)} joint positions'
        if not all(math.isfinite(q) and abs(q) <= ur5.JOINT_RANGE for q in pose):
            return f'start_pose must be finite joint positions within +-{ur5.JOINT_RANGE} rad'
        if abs(pose[values['tilt_joint']] + values['max_tilt']) > ur5.JOINT_RANGE:
            return f'the tilt joint at start_pose + max_tilt is beyond +-{ur5.JOINT_RANGE} rad'
        return None

    def validate_update(self, changes):
        values = {**self.p, **changes}
        if values['container'] != self.p['container'] and self.ctl.state in RUNNING:
            # (inference_node reads for the one it was told at the start)
            return f'container cannot change while a pour runs ({self.ctl.state.value})'
        moved = changes.get('target_air_column', self.p['target_air_column'])
        if moved != self.p['target_air_column'] and 'target_volume' not in changes:
            if values['target_volume'] > 0:  # (the same value, as a dump reloaded, is fine)
                # it would be accepted and not used: the volume is the target
                return (
                    f'target_volume is set ({values["target_volume"]:g} mL) and is the '
                    'target; set target_volume to 0.0 to use target_air_column'
                )
        reason = self.validate(values)
        j = values['tilt_joint']
        if not reason and values['start_pose'][j] != self.p['start_pose'][j]:
            # the arm's deadman turns that joint back to its read-only upright_position
            reason = (
                f'start_pose[{j}], the tilt joint, cannot change at run time: it is the arm '
                "node's upright_position, where its deadman returns the source"
            )
        return reason or self.ctl.refusal(self.pour_config(values))

    def target(self, values):
        name = values['container']
        return resolve_target(
            values['target_air_column'],
            values['target_volume'],
            self.containers[name] if name else None,
            self.span_m,
            values['min_air_column'],
        )

    def apply_update(self, changes):
        self.p.update(changes)
        self.ctl.configure(self.pour_config(self.p), lead_set='stop_lead_time' in changes)
        if {'target_air_column', 'target_volume', 'container'} & set(changes):
            via = (
                f' (target_volume {self.p["target_volume"]:.1f} mL)'
                if self.p['target_volume'] > 0
                else ''
            )
            self.get_logger().info(f'target H_a = {self.ctl.cfg.target_air_column:.4f} m{via}')

    def pour_config(self, values) -> PourConfig:
        kw = {k: v for k, v in values.items() if k in CONFIG_FIELDS}
        kw['start_pose'] = tuple(float(v) for v in kw['start_pose'])
        kw['target_air_column'], _ = self.target(values)
        kw['container'] = self.containers[values['container']] if values['container'] else None
        return PourConfig(**kw)

    # --- inputs -----------------------------------------------------------
    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_joint_states(self, msg):
        try:
            pos, vel = self.joints.read(msg)
        except ValueError as exc:
            return self.bad_joint_state(exc)
        self.ctl.on_joints(self.now(), pos, vel)

    def bad_joint_state(self, why):
        self.bad_joint_states += 1
        self.get_logger().error(f'joint_states dropped: {why}', throttle_duration_sec=5.0)

    def on_arm_state(self, msg):
        self.ctl.on_arm_state(None if msg.data == ARM_READY else msg.data)
        self.step()

    def on_program_running(self, msg):
        self.ctl.on_arm_state(driver_fault(msg.data))
        self.step()

    def on_air_column(self, msg):
        stamp = seconds(msg.header.stamp)
        self.ctl.on_air_column(self.now(), reading_of(msg), stamp or None)  # 0: unstamped
        if self.ctl.state == PourState.POURING:
            self.step()

    async def on_start(self, request, response):
        if self.claimed:  # (a Pour goal not begun yet has set this pour's target, not start's)
            refused = f'{self.claimed} is starting'
        else:
            self.claimed, self.start_aborted = 'a start', None
            try:
                refused = await self.start_pour()
            finally:
                self.claimed = None
        response.success, response.message = not refused, refused or 'pouring'
        return response

    async def start_pour(self):
        """Start a pour: None, or why it cannot start."""
        if not self.reset_client.service_is_ready():
            # a pour heard with the last pour's LSTM state would start wrong
            return 'inference reset service not available'
        # (refused here first: a pour running is not told another container)
        refused = self.ctl.start_refusal(self.now()) or await self.tell_inference()
        refused = refused or self.start_aborted
        if refused:
            return refused
        last = self.ctl.result
        try:
            self.ctl.start(self.now())
        except PourError as exc:
            return str(exc)
        self.report_settling(last)  # (if it settled only now, at this start)
        self.reset_client.call_async(Trigger.Request())
        self.get_logger().info(
            f'pour started, target {self.ctl.cfg.target_air_column:.4f} m, '
            f'stop lead {self.ctl.stop_lead_time:.3f} s'
        )
        self.step()
        return None

    async def tell_inference(self):
        """Set inference_node's container to this pour's: None, or why it is not."""
        name = self.p['container']
        if not name:  # (no container named here: inference_node reads with its own)
            return None
        if not self.inference_params.service_is_ready():
            return f'inference_node/set_parameters not available: cannot tell it {name!r}'
        told = self.inference_params.call_async(SetParameters.Request(
            parameters=[Parameter('container', value=name).to_parameter_msg()]
        ))
        await self.wait_until(told.done, TELL_INFERENCE_WAIT_S)
        if not told.done():
            self.inference_params.remove_pending_request(told)
            return self.start_aborted or (  # (an abort or a cancel ended the wait)
                f'inference_node did not answer within {TELL_INFERENCE_WAIT_S:g} s when told '
                f'container {name!r}'
            )
        result = told.result().results[0]
        if not result.successful:
            return f'inference_node refused container {name!r}: {result.reason}'
        if self.p['container'] != name:  # (set here meanwhile)
            return f'container set to {self.p["container"]!r} while inference_node was told'
        return None

    # --- the Pour action ----------------------------------------------------
    def goal_changes(self, goal) -> dict:
        """Return the parameters a goal changes: its non-zero target, its container if named."""
        changes = {}
        if goal.target_volume > 0:
            changes['target_volume'] = goal.target_volume
        elif goal.target_air_column > 0:
            changes.update(target_air_column=goal.target_air_column, target_volume=0.0)
        if goal.container:
            changes['container'] = goal.container
        return {k: v for k, v in changes.items() if v != self.p[k]}

    def on_pour_goal(self, goal):
        if self.claimed or self.ctl.state in RUNNING:
            running = self.claimed or self.ctl.state.value
            self.get_logger().warning(f'Pour goal refused: a pour is running ({running})')
            return GoalResponse.REJECT
        changes = self.goal_changes(goal)
        reason = self.validate_update(changes) if changes else None
        if reason:
            self.get_logger().warning(f'Pour goal refused: {reason}')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def on_pour_accepted(self, goal_handle):
        # claimed here, once the client has its answer (one that could not be sent
        # executes nothing, and would hold the claim for good), with no callback between
        self.claimed, self.start_aborted = 'a Pour goal', None
        goal_handle.execute()

    async def execute_pour(self, goal_handle):
        try:
            return await self.pour_goal(goal_handle)
        finally:
            self.claimed = None

    async def pour_goal(self, goal_handle):
        changes = self.goal_changes(goal_handle.request)
        refused = self.start_aborted  # (aborted before this ran: its target is not set either)
        if changes and not refused:  # as parameters: they read back as this pour's target
            # (at once: a target_air_column alone is refused while target_volume is set)
            applied = self.set_parameters_atomically(
                [Parameter(k, value=v) for k, v in changes.items()]
            )
            refused = None if applied.successful else applied.reason
        if not refused:
            await self.graph_up(goal_handle)
        if goal_handle.is_cancel_requested:  # (cancelled before it began)
            refused = 'Pour goal cancelled'
        refused = refused or self.start_aborted or await self.start_pour()
        if refused:
            self.get_logger().warning(f'Pour goal not started: {refused}')
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
            return self.pour_result(PourState.ABORTED.value, refused)
        self.goal, self.goal_ended, self.goal_ticks = goal_handle, Future(), 0
        try:
            state, reason = await self.goal_ended
        finally:
            self.goal = self.goal_ended = None
        if state == PourState.DONE.value:  # (a cancel that came after it is too late)
            goal_handle.succeed()
        elif goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return self.pour_result(state, reason)

    async def graph_up(self, goal_handle) -> None:
        """Wait up to GRAPH_WAIT_S for inference_node's services and fresh inputs."""
        def up():
            services = self.reset_client.service_is_ready() and (
                self.inference_params.service_is_ready() or not self.p['container']
            )
            return services and not self.ctl.stale_input(self.now())

        await self.wait_until(lambda: up() or goal_handle.is_cancel_requested, GRAPH_WAIT_S)

    async def wait_until(self, done, seconds) -> None:
        """Wait until done(), an abort of the claimed start, or seconds; the executor runs on."""
        deadline = time.monotonic() + seconds
        while not (done() or self.start_aborted):
            if time.monotonic() >= deadline:
                return
            tick = Future()
            # steady: a node on sim time whose clock has not started must not wait forever
            timer = self.create_timer(0.05, lambda: tick.done() or tick.set_result(None),
                                      self.waiting, clock=Clock(clock_type=ClockType.STEADY_TIME))
            try:
                await tick
            finally:
                self.destroy_timer(timer)

    def on_pour_cancel(self, goal_handle):
        if self.claimed and self.goal is None:  # not begun yet (its wait): it never does
            self.start_aborted = 'Pour goal cancelled'
        self.ctl.abort(self.now(), 'Pour goal cancelled')
        self.step()
        return CancelResponse.ACCEPT

    def pour_result(self, state, reason) -> Pour.Result:
        last = self.ctl.result.last_reading
        return Pour.Result(
            state=state,
            reason=reason,
            target_air_column=self.ctl.cfg.target_air_column,
            final_air_column=last if last is not None else math.nan,
        )

    def pour_feedback(self):
        if self.goal is None:
            return
        r = self.ctl.result
        if self.ctl.state in (PourState.DONE, PourState.ABORTED):
            if not self.goal_ended.done():
                self.goal_ended.set_result((self.ctl.state.value, r.reason))
            return
        self.goal_ticks += 1
        if self.goal_ticks % max(1, round(self.p['control_rate'] * FEEDBACK_PERIOD_S)):
            return
        last, rate = r.last_reading, self.ctl.rate()
        to_go = self.ctl.time_to_stop(self.now()) if self.ctl.state == PourState.POURING else None
        self.goal.publish_feedback(Pour.Feedback(
            state=self.ctl.state.value, air_column=last if last is not None else math.nan,
            rate=rate if rate is not None else math.nan,
            time_to_stop=to_go if to_go is not None else math.nan,
        ))

    def on_abort(self, request, response):
        was = self.ctl.state
        if self.claimed and self.goal is None:  # waiting to begin: it never does
            self.start_aborted = 'abort requested'
        self.ctl.abort(self.now(), 'abort requested')
        self.step()
        response.success = self.ctl.state == PourState.ABORTED or was in (
            PourState.IDLE,
            PourState.DONE,
        )
        response.message = self.ctl.state.value
        return response

    def on_recover(self, request, response):
        try:
            response.message = self.ctl.recover(self.now())
            response.success = True
        except PourError as exc:
            response.success, response.message = False, str(exc)
        self.get_logger().info(f'recover: {response.message}')
        self.step()
        return response

    # --- outputs ----------------------------------------------------------
    def on_timer(self):
        self.step()
        self.pour_feedback()

    def step(self):
        if self.p['arm_driver'] == ARM_DRIVERS[1]:
            cmd = tick_for_trajectory_controller(self.ctl, self.now(), self.p['goal_horizon'])
        else:
            cmd = self.ctl.tick(self.now())
        if cmd is not None:
            self.traj_pub.publish(self.trajectory(cmd))
        self.publish_state()

    def trajectory(self, cmd) -> JointTrajectory:
        msg = JointTrajectory()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.joint_names = list(self.p['joint_names'])
        if isinstance(cmd, Move):
            secs = int(cmd.duration)
            pt = JointTrajectoryPoint(
                positions=list(cmd.positions),
                time_from_start=DurationMsg(sec=secs, nanosec=int((cmd.duration - secs) * 1e9)),
            )
            msg.points = [pt]
        return msg  # no points: stop now

    def publish_state(self):
        r = self.ctl.result
        text = self.ctl.state.value + (f': {r.reason}' if r.reason else '')
        if text != self.published_state:
            self.published_state = text
            self.state_pub.publish(String(data=text))
            self.status_pub.publish(PourStateMsg(
                stamp=self.get_clock().now().to_msg(),
                state=self.ctl.state.value,
                reason=r.reason,
                target_air_column=self.ctl.cfg.target_air_column,
                air_column=math.nan if r.last_reading is None else r.last_reading,
            ))
            # (rclpy refuses two severities from one call site)
            if self.ctl.state == PourState.ABORTED:
                self.get_logger().error(f'state {text}')
            else:
                self.get_logger().info(f'state {text}')
        self.report_settling(r)

    def report_settling(self, r):
        """Log a DONE pour's level heard settling and the lead it taught, once it is final."""
        if not r.settled or r is self.reported:
            return
        self.reported = r
        cfg = self.ctl.cfg
        for line in r.summary(cfg.target_air_column, self.ctl.stop_lead_time, cfg.container):
            self.get_logger().info(line)

    def diagnostics(self):
        r = self.ctl.result
        level = ERROR if self.ctl.state == PourState.ABORTED else OK
        if self.ctl.state == PourState.IDLE and not self.ctl.has_joints:
            level = WARN
        return (
            level,
            self.published_state or '',
            {
                'state': self.ctl.state.value,
                'target_air_column': self.ctl.cfg.target_air_column,
                'container': self.p['container'],
                'last_reading': r.last_reading if r.last_reading is not None else float('nan'),
                'rate_m_s': self.ctl.rate() or 0.0,
                'stop_lead_time_s': self.ctl.stop_lead_time,
                'stale_readings': self.ctl.stale_readings,
                'implausible_readings': self.ctl.plausibility.implausible,
                'bad_joint_states': self.bad_joint_states + self.ctl.bad_joint_states,
                'reason': r.reason,
            },
        )


def main(args=None):
    run(PourControllerNode, args)


if __name__ == '__main__':
    main()
