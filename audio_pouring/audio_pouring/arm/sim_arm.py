# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
A simulated UR5-like arm: joint speed and acceleration limits and a deadman.

It executes the same two commands as the real arm node: move to a goal,
arriving after a duration (re-sent every control tick as a heartbeat), and
stop with a set deceleration. Without a fresh command for `deadman_timeout`
it stops on its own and, once commanded, turns the source back upright
(arm.Upright); at a joint limit it halts. It implements arm.Arm; step() also
takes the step length, so that a loop's fixed steps stay exact.
"""

from dataclasses import dataclass

import numpy as np

from . import ArmStatus
from . import Upright
from ..core import ur5

# UR5 (CB3/e-Series) joint speed limit; accelerations are the arm node's choice.


@dataclass(frozen=True)
class ArmLimits:
    max_speed: tuple = ur5.MAX_SPEED  # rad/s
    acceleration: float = 3.0  # rad/s^2 while following goals
    stop_deceleration: float = 4.0  # rad/s^2 for a stop
    deadman_timeout: float = 0.2  # s
    lower: tuple = (-ur5.JOINT_RANGE,) * 6  # rad
    upper: tuple = (ur5.JOINT_RANGE,) * 6


class SimArm:
    def __init__(self, positions, limits: ArmLimits = ArmLimits(), upright: Upright = Upright()):
        """upright: where it returns the source when the commands stop; None: it only stops."""
        self.limits = limits
        self.upright = upright
        self.pos = np.array(positions, float)
        self.vel = np.zeros_like(self.pos)
        self._goal = None
        self._deadline = None
        self._last_command = None
        self._stepped_at = None
        self.deadman_stops = 0
        self.limit_stops = 0  # protective stops at a joint limit
        self.upright_returns = 0  # returns upright of its own
        self._returning = False  # on its own way upright, since the commands stopped

    @property
    def moving(self) -> bool:
        return bool(np.any(np.abs(self.vel) > 1e-4))

    def move(self, now, goal, duration) -> None:
        goal = np.asarray(goal, float)
        if goal.shape != self.pos.shape or not np.all(np.isfinite(goal)):
            raise ValueError(f'goal must be {len(self.pos)} finite joint positions')
        if np.any(goal < self.limits.lower) or np.any(goal > self.limits.upper):
            raise ValueError('goal outside the joint limits')
        self._goal = goal
        self._deadline = now + max(float(duration), 1e-3)
        self._last_command = now
        self._returning = False

    def stop(self, now) -> None:
        self._goal = None
        self._last_command = now
        self._returning = False

    def refuse(self, now) -> None:
        """Stop for a command refused: no sign of life, and a return upright goes on."""
        if not self._returning:
            self._goal = None

    @property
    def returning(self) -> bool:
        """Whether it is on its own way upright (or there), since the commands stopped."""
        return self._returning

    def step(self, now, dt=None) -> ArmStatus:
        """Move the arm on by a step of dt s (None: the time since the last step; 0 at first)."""
        if dt is None:
            dt = 0.0 if self._stepped_at is None else now - self._stepped_at
        self._stepped_at = now
        lim = self.limits
        silent = self._last_command is not None and now - self._last_command > lim.deadman_timeout
        if silent and not self._returning:
            if self._goal is not None:
                self._goal = None
                if self.moving:  # (an arm already still at its goal was not stopped)
                    self.deadman_stops += 1
            self._return_upright(now)
        if self._goal is None:
            want, accel = np.zeros_like(self.vel), lim.stop_deceleration
        else:
            remaining = max(self._deadline - now, dt, 1e-9)
            cap = np.asarray(lim.max_speed)
            if self._returning:
                cap = np.minimum(cap, self.upright.speed)
            want = np.clip((self._goal - self.pos) / remaining, -cap, cap)
            # Brake in time to arrive with zero speed.
            brake = np.sqrt(2 * lim.acceleration * np.abs(self._goal - self.pos))
            want = np.clip(want, -brake, brake)
            accel = lim.acceleration
        self.vel += np.clip(want - self.vel, -accel * dt, accel * dt)
        step = self.vel * dt
        if self._goal is not None:
            # the step that would pass the goal arrives on it (a goal at a joint
            # limit must not overshoot it by a step)
            to_go = self._goal - self.pos
            brakeable = np.abs(self.vel) <= np.sqrt(2 * accel * np.abs(to_go)) + accel * dt
            arriving = (step * to_go > 0) & (np.abs(step) >= np.abs(to_go)) & brakeable
            step = np.where(arriving, to_go, step)
            self.vel[arriving] = 0.0
        self.pos += step
        lower, upper = np.asarray(lim.lower), np.asarray(lim.upper)
        if np.any(self.pos < lower) or np.any(self.pos > upper):
            # A UR halts in a protective stop at a joint limit: a stop that coasts
            # (stop_deceleration below acceleration) must not carry the arm past it.
            self.pos = np.clip(self.pos, lower, upper)
            self.vel[:] = 0.0
            self._goal = None
            self.limit_stops += 1
        return ArmStatus(tuple(self.pos.tolist()), tuple(self.vel.tolist()), self.moving)

    def _return_upright(self, now) -> None:
        goal = self.upright.goal(self.pos) if self.upright else None
        if goal is None:
            return
        j = self.upright.joint
        self._goal = np.array(goal)
        self._deadline = now + abs(goal[j] - self.pos[j]) / self.upright.speed
        self._returning = True
        self.upright_returns += 1
