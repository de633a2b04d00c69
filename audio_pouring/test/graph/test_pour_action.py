# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The Pour action of pour_controller_node, over DDS with the simulated world."""

import math

from action_msgs.msg import GoalStatus
from audio_pouring.arm import Upright
from audio_pouring.graph.monitor import Session
from audio_pouring.graph.processes import NodeProcesses
from audio_pouring.graph.processes import pour_graph
from audio_pouring.nodes.common import LATCHED_QOS
from audio_pouring_interfaces.action import Pour
from audio_pouring_interfaces.msg import PourState
import pytest
from rclpy.action import ActionClient

pytestmark = pytest.mark.graph

TOLERANCE_M = 0.003  # test_closed_loop's bar


def _client(s):
    client = ActionClient(s.node, Pour, 'pour_controller_node/pour')
    s.spin_until(client.server_is_ready, 30.0, 'the Pour action server')
    return client


def _send(s, client, goal, feedback=None):
    sent = client.send_goal_async(goal, feedback_callback=feedback)
    s.spin_until(sent.done, 10.0, 'the goal to be answered')
    return sent.result()


def _result(s, handle, timeout=90.0):
    done = handle.get_result_async()
    s.spin_until(done.done, timeout, 'the Pour result')
    return done.result()


def test_a_pour_goal_pours_to_its_target_with_feedback_and_its_result():
    feedback, status = [], []
    with NodeProcesses() as procs:
        pour_graph(procs, 'glass')
        with Session(procs) as s:
            s.node.create_subscription(PourState, 'pour_status', status.append, LATCHED_QOS)
            s.wait_connected()
            s.reset_world()
            client = _client(s)
            refused = _send(s, client, Pour.Goal(container='no_such_cup'))
            assert not refused.accepted  # an unknown container: refused, nothing changed
            handle = _send(s, client, Pour.Goal(target_air_column=0.07),
                           lambda m: feedback.append(m.feedback))
            assert handle.accepted
            s.spin_until(lambda: feedback, 30.0, 'feedback')
            busy = _send(s, client, Pour.Goal(target_air_column=0.05))
            assert not busy.accepted  # one pour at a time
            answer = _result(s, handle)
            s.spin_until(lambda: s.node.flow == 0.0, 30.0, 'the stream to stop')
            s.spin_until(lambda: status and status[-1].state == 'DONE', 10.0, 'pour_status')
            truth = s.node.truth
    r = answer.result
    print(f'Pour goal 70 mm: {r.state}, last reading {r.final_air_column * 1e3:.1f} mm, '
          f'level {truth * 1e3:.1f} mm; {len(feedback)} feedback messages')
    assert answer.status == GoalStatus.STATUS_SUCCEEDED
    assert (r.state, r.reason) == ('DONE', '')
    assert r.target_air_column == pytest.approx(0.07)
    assert abs(truth - 0.07) <= TOLERANCE_M
    assert abs(r.final_air_column - truth) <= 0.005  # the level heard at the end
    assert {f.state for f in feedback} >= {'POURING'}
    readings = [f.air_column for f in feedback if not math.isnan(f.air_column)]
    assert readings and readings[-1] < readings[0]  # the level heard rising
    # while it fills: the rate, and the time left to the stop, running down
    timed = [f for f in feedback if f.state == 'POURING' and not math.isnan(f.time_to_stop)]
    assert timed and all(f.rate < 0 for f in timed)
    assert timed[-1].time_to_stop < min(1.0, timed[0].time_to_stop)
    # the typed state: each change, stamped in order, with the numbers beside it
    assert [m.state for m in status][-4:] == ['POURING', 'STOPPING', 'RETURNING', 'DONE']
    stamps = [m.stamp.sec + 1e-9 * m.stamp.nanosec for m in status]
    assert stamps == sorted(stamps)
    assert status[-1].target_air_column == pytest.approx(0.07)
    assert status[-1].air_column == pytest.approx(r.final_air_column, abs=0.002)


def test_cancelling_a_pour_goal_aborts_it_upright_without_a_spill():
    upright = Upright()
    feedback = []
    with NodeProcesses() as procs:
        pour_graph(procs, 'glass')
        with Session(procs) as s:
            n = s.node
            s.wait_connected()
            s.reset_world()
            client = _client(s)
            handle = _send(s, client, Pour.Goal(target_air_column=0.03),
                           lambda m: feedback.append(m.feedback))
            assert handle.accepted
            s.spin_until(lambda: n.flow > 0.0, 30.0, 'the stream')
            cancel = handle.cancel_goal_async()
            s.spin_until(cancel.done, 10.0, 'the cancel to be answered')
            answer = _result(s, handle, 30.0)
            s.spin_until(
                lambda: abs(n.joint_log[-1][2][upright.joint] - upright.position)
                <= upright.tolerance and n.flow == 0.0,
                30.0,
                'the arm upright and the stream stopped',
            )
            assert n.state.startswith('ABORTED'), n.state
            spilled = n.spilled
    assert answer.status == GoalStatus.STATUS_CANCELED
    assert answer.result.state == 'ABORTED' and 'cancelled' in answer.result.reason
    assert spilled == 0.0
