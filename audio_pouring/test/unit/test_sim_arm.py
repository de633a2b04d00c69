# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The simulated UR5 of fake_arm_node and the lockstep loop: limits and stops."""

from audio_pouring.arm import Upright
from audio_pouring.arm.sim_arm import ArmLimits
from audio_pouring.arm.sim_arm import SimArm
import numpy as np

DT = 0.004
HOME = (0.0, -1.5, 1.5, -1.5, -1.5, 5.9)


def run(arm, seconds, command):
    """Step the arm for `seconds`, calling command(t) each step; the highest wrist_3."""
    top = -np.inf
    for k in range(int(seconds / DT)):
        t = k * DT
        command(t)
        arm.step(t, DT)
        top = max(top, arm.pos[5])
    return top


def test_a_goal_at_a_joint_limit_is_reached_without_passing_it():
    arm = SimArm(HOME, ArmLimits(acceleration=3.0))
    goal = HOME[:5] + (6.28,)
    top = run(arm, 5.0, lambda t: arm.move(t, goal, 0.5))  # the heartbeat each step
    assert top <= 6.28 and arm.pos[5] > 6.27
    assert arm.limit_stops == 0 and not arm.moving


def test_a_stop_that_coasts_into_a_joint_limit_halts_there():
    # braking for a stop (0.5 rad/s^2) is gentler than for a goal (40): a stop sent
    # just before the goal at the limit carried the arm on to 16 rad
    arm = SimArm(HOME, ArmLimits(acceleration=40.0, stop_deceleration=0.5))
    goal = HOME[:5] + (6.28,)

    def command(t):
        if arm.pos[5] < 5.98:
            arm.move(t, goal, 0.2)
        else:
            arm.stop(t)

    top = run(arm, 5.0, command)
    assert top == 6.28 and arm.pos[5] == 6.28
    assert arm.limit_stops == 1 and not arm.moving


def test_moves_keep_to_the_speed_limit():
    arm = SimArm(HOME, ArmLimits(max_speed=(1.0,) * 6))
    goal = (1.0, -1.5, 1.5, -1.5, -1.5, 5.9)
    fastest = 0.0
    for k in range(500):
        arm.move(k * DT, goal, 0.01)  # asks for 100 rad/s
        arm.step(k * DT, DT)
        fastest = max(fastest, np.abs(arm.vel).max())
    assert 0.99 < fastest <= 1.0


def test_a_goal_too_near_to_brake_for_is_passed_and_come_back_to():
    # landing on it would stop the arm from full speed in one step
    arm = SimArm(HOME[:5] + (0.0,), ArmLimits(acceleration=3.0))
    run(arm, 1.0, lambda t: arm.move(t, HOME[:5] + (6.0,), 0.5))  # speeding up
    fast = abs(arm.vel[5])
    assert fast > 2.9
    arm.move(1.0, HOME[:5] + (arm.pos[5] + 0.003,), 0.5)
    arm.step(1.0, DT)
    assert abs(arm.vel[5]) >= fast - 3.0 * DT - 1e-9  # braking at its acceleration, no faster


def test_the_deadman_counts_a_stop_only_of_an_arm_that_was_moving():
    arm = SimArm(HOME, ArmLimits(), upright=None)  # (it only stops)
    goal = HOME[:5] + (6.0,)
    # commands (due at 0.5 s) until the arm is there, then none: the deadman drops a
    # goal that the arm stands still on
    run(arm, 3.0, lambda t: arm.move(t, goal, 0.5 - t) if t < 2.0 else None)
    assert not arm.moving and arm.deadman_stops == 0
    # commands that end mid-move: the deadman stops it, and says so
    run(arm, 1.0, lambda t: arm.move(t, HOME, 2.0) if t < 0.2 else None)
    assert arm.deadman_stops == 1 and not arm.moving and arm.pos[5] > HOME[5] + 0.01


def test_when_the_commands_stop_the_arm_turns_the_source_upright_at_its_own_speed():
    upright = Upright(joint=5, position=0.8, speed=0.3)
    start = HOME[:5] + (0.8,)
    arm = SimArm(start, ArmLimits(deadman_timeout=0.2), upright)
    run(arm, 1.0, lambda t: None)  # never commanded: it stays where it is
    assert arm.pos[5] == 0.8 and not arm.moving
    tilt = start[:5] + (1.8,)
    speeds = []

    def pour_then_die(t):  # a controller tilting at 0.5 rad/s, killed at 1 s
        if t < 1.0:
            arm.move(t, tilt, (1.8 - arm.pos[5]) / 0.5)
        else:
            speeds.append(-arm.vel[5])  # toward upright

    run(arm, 6.0, pour_then_die)
    assert arm.deadman_stops == 1 and arm.upright_returns == 1 and arm.returning
    assert abs(arm.pos[5] - 0.8) <= upright.tolerance and not arm.moving
    assert 0.29 < max(speeds) <= upright.speed + 1e-9
    assert np.allclose(arm.pos[:5], start[:5])  # only the tilt joint turned
    arm.stop(6.0)  # a controller back: its commands win again
    assert not arm.returning


def test_refused_commands_stop_the_arm_but_it_still_turns_upright():
    upright = Upright(joint=5, position=0.8, speed=0.3)
    start = HOME[:5] + (0.8,)
    arm = SimArm(start, ArmLimits(deadman_timeout=0.2), upright)
    tilt = start[:5] + (1.8,)
    run(arm, 1.0, lambda t: arm.move(t, tilt, (1.8 - arm.pos[5]) / 0.5))
    for k in range(int(7.0 / DT)):  # then commands that cannot be followed, each step
        t = 1.0 + k * DT
        arm.refuse(t)
        arm.step(t, DT)
        if k == int(0.1 / DT):
            assert arm.pos[5] > 1.2 and not arm.returning  # stopped, not on the old move
    assert arm.upright_returns == 1 and abs(arm.pos[5] - 0.8) <= upright.tolerance
