# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The whole loop, every node in its own process, over real DDS (loopback).

fake_arm_node + fake_mic_node (the liquid world) + spectrogram_node +
inference_node (the shipped model) + pour_controller_node, started by the
orchestrator; an in-process monitor starts pours and watches the truth.
"""

import os
import shutil
import signal
import time

from audio_pouring.arm import Upright
from audio_pouring.core import ur5
from audio_pouring.core.containers import load_containers
from audio_pouring.core.control import PourConfig
from audio_pouring.graph.monitor import Session
from audio_pouring.graph.processes import NodeProcesses
from audio_pouring.graph.processes import pour_graph
from audio_pouring.resources import default_containers_file
import numpy as np
import pytest

# glass is inside the model's training geometry; tall_vase (mouth radius 18 mm,
# 240 mm tall) is outside it.
TARGETS = {'glass': (0.04, 0.07, 0.10), 'tall_vase': (0.04, 0.07, 0.10)}
# The acceptance bar (issue 3), for both containers; the DDS runs that hold it:
# docs/decisions.md, "The closed-loop test's 3 mm bar".
TOLERANCE_M = 0.003
# Each pour's stream ends in drops, as a real pour's does (the lip drains): they
# ring the air column while the arm returns, and must read as no pour, neither
# as liquid nor into the stop lead the controller learns. In lockstep (glass,
# tall_vase and wide_jar, 30 drops/s decaying over 1.2 s) the pours ended
# exactly as with a clean end.
DRIPS = {'drip_rate': 20.0, 'drip_decay': 0.8}


def _stop_line(procs) -> str:
    """Return the controller's account of its last stop: reading, rate, level heard, lead."""
    lines = [x for x in procs.log('pour_controller_node').splitlines() if 'stopped at' in x]
    return lines[-1].split(']: ', 1)[-1] if lines else 'no stop logged'


@pytest.mark.parametrize('container', sorted(TARGETS))
def test_pours_stop_on_target(container):
    containers = load_containers(default_containers_file())
    with NodeProcesses() as procs:
        pour_graph(procs, container, mic=DRIPS)
        with Session(procs) as s:
            s.wait_connected()
            # a first pour, not scored: the controller learns its stop lead time
            # from it (README, "The stop lead time learns")
            s.reset_world()
            first = s.pour(0.07)
            print(
                f'{container} first pour to 70 mm: {(first.final_m - 0.07) * 1e3:+.1f} mm; '
                + _stop_line(procs)
            )
            for target in TARGETS[container]:
                s.reset_world()
                rec = s.pour(target)
                err = rec.final_m - target
                ml = (
                    containers[container].volume_for_air_column(rec.final_m)
                    - containers[container].volume_for_air_column(target)
                ) * 1e6
                print(
                    f'{container} target {target * 1e3:.0f} mm: final {rec.final_m * 1e3:.1f} mm '
                    f'({err * 1e3:+.1f} mm, {ml:+.1f} mL), {rec.final_state}; readings - truth '
                    f'over the last 1 s before the stop '
                    f'{rec.perception_error_before_stop() * 1e3:+.1f} mm; ' + _stop_line(procs)
                )
                assert rec.final_state == 'DONE', rec.states
                assert abs(err) <= TOLERANCE_M
                assert rec.spilled_m3 == 0.0


def test_killing_the_mic_aborts_within_perception_timeout():
    timeout = 0.25
    # One CI run aborted here 174 ms after the kill on 'no joint_states for more
    # than 0.200 s': the kill had blacked out the arm's shared-memory delivery to
    # the controller (graph.env; user data now goes over UDP)
    with NodeProcesses() as procs:
        pour_graph(procs, 'glass', controller={'perception_timeout': timeout})
        with Session(procs) as s:
            s.wait_connected()
            s.pour_until_heard()
            procs.kill('fake_mic_node', signal.SIGKILL)
            killed = time.time()  # once it is dead: a late clock reading only shortens took
            s.spin_until(lambda: s.node.state.startswith('ABORTED'), 5.0, 'ABORTED')
            took = s.node.state_sent_at - killed  # by the controller's clock, not when seen
            arm = s.node.diagnostics.get('fake_arm_node', (None, '', {}))[2]
            print(
                f'aborted {took * 1e3:.0f} ms after the mic died: {s.node.state}; the arm '
                f"went {arm.get('max_tick_gap_ms', '?')} ms at most without joint_states"
            )
            assert 'stale perception' in s.node.state
            assert took <= timeout + 0.05


def test_the_graph_pours_under_a_namespace():
    # services at the root (/start, /reset) collided between two cells on one domain
    with NodeProcesses(namespace='/cell_2') as procs:
        pour_graph(procs, 'glass')
        with Session(procs) as s:
            s.wait_connected()
            services = dict(s.node.get_service_names_and_types())
            assert '/cell_2/pour_controller_node/start' in services
            assert '/cell_2/inference_node/reset' in services and '/start' not in services
            rec = s.pour(0.07)
            assert rec.final_state == 'DONE', rec.final_state
            assert abs(rec.final_m - 0.07) < TOLERANCE_M


def test_the_loop_pours_through_a_trajectory_controller_that_refuses_empty_trajectories():
    # the UR ROS 2 driver's scaled_joint_trajectory_controller: the stop must hold the arm
    with NodeProcesses() as procs:
        pour_graph(
            procs, 'glass', controller={'arm_driver': 'ur_driver'},
            arm={'trajectory_controller': True},
        )
        with Session(procs) as s:
            s.wait_connected()
            rec = s.pour(0.07)
            assert rec.final_state == 'DONE', rec.final_state
            assert abs(rec.final_m - 0.07) < TOLERANCE_M
            arm = s.node.diagnostics['fake_arm_node'][2]
            assert int(arm['rejected_commands']) == 0  # no empty trajectory was sent


def test_an_arm_whose_joints_have_other_names_pours_when_the_nodes_are_told_them():
    names = [f'ur5_{n}' for n in ur5.JOINTS]  # a driver with a tf prefix
    with NodeProcesses() as procs:
        told = {'joint_names': names}
        pour_graph(procs, 'glass', arm=told, controller=told, mic=told)
        with Session(procs) as s:
            s.wait_connected()
            s.pour_until_heard(0.5)  # the stream runs: the arm tilted on the commands
            assert s.node.joint_log[-1][1] > 0.01


def test_a_stalled_controller_resumes_and_the_arm_turns_upright_meanwhile():
    stall_s = 0.8
    with NodeProcesses() as procs:
        pour_graph(procs, 'glass')
        with Session(procs) as s:
            s.wait_connected()
            s.pour_until_heard(0.5)
            n = s.node
            arm = n.diagnostics
            s.spin_until(lambda: 'fake_arm_node' in arm, 10.0, 'the arm diagnostics')
            deadman_stops = int(arm['fake_arm_node'][2]['deadman_stops'])
            controller = procs.procs['pour_controller_node']
            controller.send_signal(signal.SIGSTOP)
            stopped = n.t()
            s.spin_for(stall_s)  # the fault injected: the controller process is frozen
            controller.send_signal(signal.SIGCONT)
            resumed = n.t()
            s.spin_until(lambda: n.state.startswith(('DONE', 'ABORTED')), 60.0, 'the pour to end')
            # Turned upright during the stall, the source stopped pouring: the pour goes on
            # to DONE, or ends for want of sound, once the controller tilts it again. It
            # must not end on its own stall: judged from a queue it had not read, the
            # controller once aborted healthy pours on 'no joint_states'.
            assert n.state == 'DONE' or 'no reading' in n.state, n.state
            assert n.spilled == 0.0
            # The arm's own count says its deadman stopped it, and its own clock that
            # it kept publishing meanwhile. Two CI runs' test process heard no
            # joint_states of the stall's last 0.4 s (best effort, depth 5), by receipt
            # times or by the arm's stamps; those it heard show it stopped or turning upright.
            try:
                s.spin_until(
                    lambda: int(arm['fake_arm_node'][2]['deadman_stops']) > deadman_stops,
                    5.0,
                    "the deadman's stop in the arm's diagnostics",
                )
            except TimeoutError as exc:
                # keep the evidence: the arm's counters, the joint_states near the stall
                # (a failure here once came from stale Fast DDS shared memory: docs/decisions.md)
                near = [j for j in n.joint_log if stopped - 0.5 < j[3] < resumed + 0.5]
                raise AssertionError(
                    f"{exc}; before the stall {deadman_stops}; the arm's diagnostics "
                    f"{arm['fake_arm_node']}; stall {stopped:.3f}-{resumed:.3f}; "
                    f'{len(near)} joint_states heard near it, fastest '
                    f'{max((j[1] for j in near), default=0.0):.4f}'
                ) from exc
            gap_ms = float(arm['fake_arm_node'][2]['max_tick_gap_ms'])
            print(f"the arm's longest gap between joint_states while moving: {gap_ms:.0f} ms")
            assert gap_ms < 1e3 * stall_s / 2
            during = [v for _, v, _, stamp in n.joint_log if stopped + 0.4 < stamp < resumed]
            stamps = np.array([j[3] for j in n.joint_log])
            gaps = np.diff(stamps[(stamps > stopped - 1.0) & (stamps < resumed + 1.0)])
            print(f'longest gap in the joint_states heard near it: {gaps.max(initial=0):.3f} s')
            fastest = max(during, default=0.0)
            print(f'{len(during)} joint_states heard late in the stall, max speed {fastest:.4f}')
            # stopped by the deadman, then on its own way upright, no faster than that
            assert int(arm['fake_arm_node'][2]['upright_returns']) >= 1
            assert fastest <= Upright().speed * 1.05


def test_killing_the_controller_stops_the_arm_then_turns_it_upright_without_a_spill():
    deadman, decel = 0.2, 4.0
    upright = Upright()  # fake_arm_node's defaults: start_pose's tilt joint, 0.3 rad/s
    with NodeProcesses() as procs:
        pour_graph(procs, 'glass', arm={'deadman_timeout': deadman, 'stop_deceleration': decel})
        with Session(procs) as s:
            s.wait_connected()
            s.pour_until_heard(0.5)
            n = s.node
            assert n.joint_log[-1][1] > 0.01  # it is tilting
            procs.kill('pour_controller_node', signal.SIGKILL)
            killed = n.t()
            s.spin_until(
                lambda: n.joint_log[-1][0] > killed
                and abs(n.joint_log[-1][2][upright.joint] - upright.position) <= upright.tolerance
                and n.joint_log[-1][1] < 1e-4,
                15.0,
                'the arm upright and still',
            )
            s.spin_until(lambda: n.flow == 0.0, 15.0, 'the flow to end')
            # on the arm's own stamps (same clock), so that a stall of this process
            # does not count: a CI run once heard the stop 3 s late here
            stamps = np.array([j[3] for j in n.joint_log])
            q = np.array([j[2] for j in n.joint_log])
            k = int(np.searchsorted(stamps, killed))  # the first state after the kill
            tilt = q[:, upright.joint]
            peak = k + int(np.argmax(tilt[k:]))  # where the deadman's stop left it
            # (the arm's own velocities: its stamps are its timer's, which jitters)
            back = max(j[1] for j in n.joint_log[peak:])
            print(
                f'tilt peaked {(stamps[peak] - killed) * 1e3:.0f} ms after the controller died '
                f'(arm stamps), {(tilt[peak] - tilt[k]) * 1e3:.1f} mrad on; back upright at '
                f'{back:.3f} rad/s; H_a {n.truth * 1e3:.1f} mm, spilled {n.spilled * 1e6:.2f} mL'
            )
            # the last command's deadline + braking from the tilt speed, + one message;
            # and no further than the tilt speed goes in that time
            allowed_s = deadman + 0.05 / decel + 0.05
            assert stamps[peak] - killed <= allowed_s
            assert tilt[peak] - tilt[k] <= PourConfig().tilt_speed * allowed_s
            assert back <= upright.speed + 1e-6
            assert np.allclose(q[-1][:5], q[k][:5], atol=1e-4)  # only the tilt joint turned
            assert n.spilled == 0.0 and n.truth > 0.0


def _rejected(results):
    return len(results) == 1 and not results[0].successful and results[0].reason


@pytest.mark.parametrize(
    'value, why', [(-0.02, 'model span'), (0.5, 'container height'), ('0.05', 'type')]
)
def test_bad_targets_are_rejected_with_a_reason_and_change_nothing(value, why):
    with NodeProcesses() as procs:
        procs.start('pour_controller_node', {'container': 'glass', 'target_air_column': 0.06})
        with Session(procs) as s:
            s.spin_until(s.node.param_client.service_is_ready, 30.0, 'the controller')
            results = s.set_controller_params(target_air_column=value)
            assert _rejected(results), results
            print(f'{value!r}: {results[0].reason}')
            from rcl_interfaces.srv import GetParameters

            cli = s.node.create_client(GetParameters, 'pour_controller_node/get_parameters')
            s.spin_until(cli.service_is_ready, 10.0, 'get_parameters')
            got = s.call(cli, GetParameters.Request(names=['target_air_column']))
            assert got.values[0].double_value == pytest.approx(0.06)


@pytest.mark.parametrize('value', ['-0.02', '0.5', 'abc'])
def test_bad_targets_are_refused_at_start_up(value):
    with NodeProcesses() as procs:
        procs.start('pour_controller_node', {'container': 'glass', 'target_air_column': value})
        assert procs.reap('pour_controller_node') != 0
        log = procs.log('pour_controller_node')
        assert 'target_air_column' in log, log[-2000:]


def test_a_target_volume_sets_the_air_column_target_through_the_container():
    glass = load_containers(default_containers_file())['glass']
    with NodeProcesses() as procs:
        procs.start('pour_controller_node', {'container': 'glass'})
        with Session(procs) as s:
            n = s.node
            s.spin_until(n.param_client.service_is_ready, 30.0, 'the controller')
            results = s.set_controller_params(target_volume=10000.0)
            assert _rejected(results) and 'capacity' in results[0].reason, results
            assert s.set_controller_params(target_volume=100.0)[0].successful
            want = float(glass.air_column_for_volume(100e-6))

            def target():
                d = n.diagnostics.get('pour_controller_node')
                return float(d[2]['target_air_column']) if d else None

            s.spin_until(
                lambda: target() is not None and abs(target() - want) < 1e-5, 10.0, 'the target'
            )
            print(f'100 mL in the glass -> target H_a {want * 1e3:.1f} mm')


def test_the_orchestrator_removes_its_logs_after_a_clean_run_and_keeps_them_after_an_error():
    with NodeProcesses() as procs:
        procs.start('fake_arm_node')
    assert not procs.workdir.exists()
    with pytest.raises(RuntimeError), NodeProcesses() as failed:
        failed.start('fake_arm_node')
        raise RuntimeError('a failing test')
    assert (failed.workdir / 'fake_arm_node.log').is_file()
    shutil.rmtree(failed.workdir)
    with NodeProcesses(keep_logs=True) as kept:
        pass
    assert kept.workdir.is_dir()
    shutil.rmtree(kept.workdir)


def test_a_node_started_with_sigint_ignored_still_stops_on_an_early_sigint():
    # A local CI run, started as a background job, ran the tests with SIGINT ignored,
    # and the nodes inherited it: a SIGINT sent during a node's imports was lost, and
    # the node spun on until it was killed.
    inherited = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with NodeProcesses() as procs:
            procs.start('fake_arm_node')  # and stopped at once, mid-import
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert not procs.hung
    assert not procs.workdir.exists()


def test_a_node_that_dies_after_the_last_check_fails_the_block_and_keeps_its_log():
    # it used to end the block cleanly, its log deleted with the folder
    joined = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_LOG_DIR')}
    with pytest.raises(RuntimeError, match=r"\['fake_arm_node'\]"), NodeProcesses() as procs:
        arm = procs.start('fake_arm_node')
        procs.start('fake_mic_node')
        # both up first: a node SIGINTed while Python itself still starts exits 1, and the
        # block would name it beside the arm
        with Session(procs) as s:
            s.spin_until(
                lambda: {'fake_arm_node', 'fake_mic_node'} <= set(s.node.get_node_names()),
                60.0, 'both nodes in the graph',
            )
        arm.send_signal(signal.SIGABRT)
        arm.wait(timeout=10)
    assert (procs.workdir / 'fake_arm_node.log').is_file()
    shutil.rmtree(procs.workdir)
    # the graph's variables do not outlive it (its log folder is gone)
    assert {k: os.environ.get(k) for k in joined} == joined
