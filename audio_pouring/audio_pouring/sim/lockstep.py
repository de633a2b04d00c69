# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The simulated pour loop in one process, in lockstep, without DDS.

The same parts as the node graph (PouringScene as fake_mic_node,
the streaming estimator as spectrogram_node + inference_node, PourController,
SimArm as fake_arm_node), stepped one audio block at a time, so hundreds of
pours run faster than real time for the benchmark. The node graph itself is
exercised as separate processes by the closed-loop tests and `make demo`.

A Faults object breaks the loop where the graph can break: the controller
killed or stalled (a stalled one reads its queue when it resumes), perception
gone, the link to the arm down, the audio bad; the fault campaign
(bench/faults.py) draws them. The default breaks nothing.
"""

from dataclasses import dataclass
from dataclasses import replace
from typing import Optional

import numpy as np

from .scene import PouringScene
from ..arm import Arm
from ..arm.sim_arm import ArmLimits
from ..arm.sim_arm import SimArm
from ..core.containers import Container
from ..core.contracts import sample_refusal
from ..core.control import PourConfig
from ..core.control import PourController
from ..core.control import PourState
from ..core.control import Stop
from ..core.estimator import StreamingEstimator
from ..core.model import PouringNet
from ..core.sample_clock import RateCheck
from ..core.stop_lead import StopLead

ARM_DT = 0.004  # s, as fake_arm_node's 250 Hz
SETTLE_S = 1.0  # after the arm is back, let the last drops land


class Faults:
    """Where the loop breaks, by time t (s since the start); this one breaks nothing."""

    def controller_runs(self, t) -> bool:
        """Whether the controller reads its inputs and ticks."""
        return True

    def controller_killed(self, t) -> bool:
        """Whether it is dead (else, not running, it is stalled: its inputs queue)."""
        return False

    def perception_alive(self, t) -> bool:
        """Whether readings reach the controller."""
        return True

    def link_up(self, t) -> bool:
        """Whether joint states reach the controller and its commands the arm."""
        return True

    def audio(self, t, samples):
        """Return the audio that perception hears of a block."""
        return samples

    def meddle(self, t, ctl: PourController) -> None:
        """Change the running controller's settings, as a parameter call would."""


@dataclass
class PourOutcome:
    container: str
    target_m: float
    final_m: float  # true H_a once everything has landed
    state: str
    reason: str
    stop_time_s: float  # from start
    spilled_m3: float
    error_m: float
    error_m3: float  # volume error (+: too much liquid)
    rate_at_stop: float  # m/s, the controller's H_a rate when it stopped
    flow_at_stop: float  # m^3/s landing in the target when the controller stopped
    # m: the level the controller stopped on (its last reading carried on to the stop)
    # minus the true H_a then; None if it never had one
    reading_error_at_stop: Optional[float]
    stop_lead_after: float  # s: the controller's stop lead time, learned from this pour
    trace: dict  # time series for plots
    final_positions: tuple = ()  # rad, the arm at the end
    last_reading_at: Optional[float] = None  # s: the last reading the controller took


def simulate_pour(
    model: PouringNet,
    container: Container,
    target_m: float,
    *,
    compensation=True,
    pour_cfg: PourConfig = None,
    stop_lead: StopLead = None,
    seed=0,
    max_s=60.0,
    record=False,
    faults: Faults = None,
    **scene_kwargs
) -> PourOutcome:
    """
    One pour; scene_kwargs go to PouringScene (noise, snr_db, gain_db, ...).

    stop_lead: the lead time the controller goes on from and learns into, as
    pour_controller_node's does across its pours; None: pour_cfg's, afresh.
    faults: where the loop breaks (Faults); None: nowhere.
    """
    faults = faults or Faults()
    base = pour_cfg or PourConfig()
    # (the controller is told the container, as pour_controller_node is by `container`)
    cfg = replace(
        base, target_air_column=target_m, stop_compensation=compensation, container=container
    )
    scene = PouringScene(container, seed=seed, **scene_kwargs)
    world, block_s = scene.world, scene.block_s
    # the arm's steps fill each audio block exactly: t stays the sound's clock
    arm_steps = int(round(block_s / ARM_DT))
    arm_dt = block_s / arm_steps
    arm = SimArm(cfg.start_pose, ArmLimits())
    est = StreamingEstimator(model, scene.sample_rate, container.mouth_radius)
    ctl = PourController(cfg, stop_lead)
    t = 0.0
    ctl.on_joints(t, arm.pos, arm.vel)
    ctl.on_air_column(t, None)  # in lockstep, perception is alive by construction
    ctl.start(t)
    est.reset()
    trace = {k: [] for k in ('t', 'true', 'pred', 'flow', 'tilt')}
    done_at = flow_at_stop = true_at_stop = None
    held = []  # what a stalled controller has not read yet
    rate_check = RateCheck(scene.sample_rate)
    last_reading_at = None

    def send(cmd, now):
        if faults.link_up(now):
            _send(cmd, arm, now)

    def to_controller(now, reading, *args):
        """Hand the controller an input (a reading: then it ticks); a stalled one queues it."""
        nonlocal last_reading_at
        if not faults.controller_runs(now):
            if not faults.controller_killed(now):
                held.append((reading, args))
            return
        while held:  # resumed: it reads its queue first
            _take(held.pop(0), now)
        _take((reading, args), now)
        if reading:
            last_reading_at = now

    def _take(item, now):
        reading, args = item
        if reading:
            ctl.on_air_column(now, *args)  # est was reset at t = 0: the same clock
            send(ctl.tick(now), now)
        else:
            ctl.on_joints(now, *args)

    while t < max_s:
        # the arm, at its own rate, following the controller's latest command
        for _ in range(arm_steps):
            status = arm.step(t, arm_dt)
            t += arm_dt
            if faults.link_up(t):
                to_controller(t, False, status.positions, status.velocities)
        tilt = status.positions[cfg.tilt_joint]
        audio = faults.audio(t, scene.step(tilt))
        # what spectrogram_node refuses, perception never hears
        refused = sample_refusal(audio) or rate_check.push(t, len(audio))
        for r in [] if refused else est.push(audio):
            ha = None if r.air_column_mm is None else r.air_column_mm / 1000.0
            if faults.perception_alive(t):
                to_controller(t, True, ha, r.time_s)
            if record:
                trace['pred'].append((t, np.nan if ha is None else ha))
        if faults.controller_runs(t):
            faults.meddle(t, ctl)
            send(ctl.tick(t), t)
        if flow_at_stop is None and ctl.result.stop_time is not None:
            flow_at_stop, true_at_stop = world.flow_in, world.air_column
        if record:
            for k, v in (
                ('t', t),
                ('true', world.air_column),
                ('flow', world.flow_in),
                ('tilt', tilt),
            ):
                trace[k].append(v)
        ended = ctl.state in (PourState.DONE, PourState.ABORTED) or faults.controller_killed(t)
        if ended and not status.moving:
            done_at = done_at or t
            if t - done_at > SETTLE_S and world.flow_in == 0.0:
                break
        else:
            done_at = None
    ctl.conclude()  # (its stream has ended by now, unless it rang on to max_s)
    r = ctl.result
    final = world.air_column
    read_err = None
    if r.air_column_at_stop is not None and true_at_stop is not None:
        read_err = r.air_column_at_stop - true_at_stop
    err_v = float(
        container.volume_for_air_column(final) - container.volume_for_air_column(target_m)
    )
    return PourOutcome(
        container.name,
        target_m,
        final,
        ctl.state.value,
        r.reason,
        (r.stop_time or t) - (r.start_time or 0.0),
        world.spilled,
        final - target_m,
        err_v,
        r.rate_at_stop,
        flow_at_stop,
        read_err,
        ctl.stop_lead_time,
        trace,
        tuple(arm.pos.tolist()),
        last_reading_at,
    )


def _send(cmd, arm: Arm, t):
    """Hand the controller's command (None: nothing new) to the arm."""
    if cmd is None:
        return
    if isinstance(cmd, Stop):
        arm.stop(t)
    else:
        arm.move(t, cmd.positions, cmd.duration)
