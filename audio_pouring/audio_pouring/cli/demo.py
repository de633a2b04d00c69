# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The simulated closed-loop pour (`make demo`, `audio-pouring demo`).

Starts the five nodes as separate processes, waits for them to connect, pours
to the target, prints target vs final true H_a (mm and mL) and the stop time,
writes a PNG of the pour, and stops everything. (The latency from audio to
stop command is the latency bench's: `make bench`.)
"""

from pathlib import Path

import numpy as np

from ..core.containers import load_containers
from ..core.containers import unknown_container
from ..core.model_config import read_model_config
from ..core.targets import resolve_target
from ..resources import default_containers_file
from ..resources import default_model_path


def run_demo(
    container='glass', target_m=0.05, png='pour_demo.png', log=print, record=None, pours=1
):
    """
    Pour to target_m, or `pours` times to targets spread around it (+-50 %).

    record: a folder for pour_recorder_node to put each pour's bag in (how the
    fine-tuning data of README "Fine-tuning" was made). Returns each pour's record.
    """
    from ..graph.monitor import Session
    from ..graph.processes import NodeProcesses
    from ..graph.processes import pour_graph

    containers = load_containers(default_containers_file())
    reason = unknown_container(containers, container)
    if reason:
        raise ValueError(reason)
    if pours < 1:
        raise ValueError(f'--pours must be at least 1, got {pours}')
    c = containers[container]
    targets = [target_m] if pours == 1 else list(np.linspace(0.5, 1.5, pours) * target_m)
    span_m = read_model_config(default_model_path()).span_m
    for i, t in enumerate(targets):
        _, reason = resolve_target(float(t), 0.0, c, span_m)
        if reason:  # before the nodes start, not at the i-th pour
            raise ValueError(f'pour {i + 1} of {pours}, to {t:.4f} m: {reason}')
    records = []
    with NodeProcesses(keep_logs=True) as procs:
        log(f'starting {6 if record else 5} nodes (logs in {procs.workdir}) ...')
        pour_graph(procs, container)
        if record:
            procs.start('pour_recorder_node', {'folder': str(Path(record).resolve())})
        with Session(procs) as s:
            s.wait_connected()
            for i, target_m in enumerate(targets):
                s.reset_world()
                log(
                    f'pouring into {container!r} (height {c.height * 1e3:.0f} mm), '
                    f'target H_a {target_m * 1e3:.1f} mm ...'
                )
                rec = s.pour(target_m)
                records.append(rec)
                if record:
                    s.spin_until(
                        lambda: procs.log('pour_recorder_node').count('recorded ') > i,
                        10.0,
                        'the bag',
                    )
                    bag = procs.log('pour_recorder_node').split('recorded ')[-1].split(':')[0]
                    log(f'{rec.final_state}, final {rec.final_m * 1e3:.1f} mm; recorded -> {bag}')
    final = rec.final_m
    err_ml = (c.volume_for_air_column(final) - c.volume_for_air_column(target_m)) * 1e6
    stop_t = (rec.stop_commands[0] - rec.start_t) if rec.stop_commands else float('nan')
    log(f'result: {rec.final_state}')
    log(
        f'target H_a {target_m * 1e3:.1f} mm, final true H_a {final * 1e3:.1f} mm: '
        f'error {(final - target_m) * 1e3:+.1f} mm = {err_ml:+.1f} mL'
    )
    log(f'stop command {stop_t:.2f} s after start')
    if png:
        plot_record(rec, c, png)
        log(f'plot -> {Path(png).resolve()}')
    return records


def plot_record(rec, container, path):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from ..core.dsp import DspConfig
    from ..core.dsp import Resampler
    from ..core.dsp import spectrogram_db

    t0 = rec.start_t
    fig, (spec_ax, ax) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    if rec.audio:  # the spectrogram the graph heard (chunks as the monitor got them)
        dsp = DspConfig()
        rate = rec.audio[0][2]
        frames = spectrogram_db(Resampler(rate).push(np.concatenate([a for _, a, _ in rec.audio])))
        start = rec.audio[0][0] - t0
        top = int(4000 / (dsp.sample_rate / dsp.n_fft))
        spec_ax.imshow(
            frames[:, :top].T,
            origin='lower',
            aspect='auto',
            cmap='magma',
            extent=[start, start + len(frames) * dsp.hop_s, 0, 4.0],
            vmin=frames.max() - 70,
            vmax=frames.max(),
        )
    spec_ax.set_ylabel('frequency (kHz)')
    spec_ax.set_title('what the microphone heard')
    tt, tv = np.array(rec.truth).T if rec.truth else ([], [])
    ax.plot(np.asarray(tt) - t0, np.asarray(tv) * 1e3, label='true H_a', lw=2)
    if rec.readings:
        rt, rv = np.array(rec.readings).T
        ax.plot(rt - t0, rv * 1e3, '.', ms=2, label='PouringNet H_a')
    ax.axhline(rec.target_m * 1e3, color='k', ls='--', lw=1, label='target')
    for t in rec.stop_commands[:1]:
        ax.axvline(t - t0, color='r', lw=1, label='stop command')
        spec_ax.axvline(t - t0, color='w', lw=1)
    ax.set_xlabel('time since start (s)')
    ax.set_ylabel('air column H_a (mm)')
    ax.set_title(
        f'{container.name}: {rec.final_state}, final {rec.final_m * 1e3:.1f} mm '
        f'(target {rec.target_m * 1e3:.1f} mm)'
    )
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


HELP = 'the simulated closed-loop pour, every node its own process'


def add_arguments(p):
    p.add_argument('--container', default='glass', help='a container of config/containers.yaml')
    p.add_argument('--target', type=float, default=0.05, help='target air column H_a (m)')
    p.add_argument('--png', default='pour_demo.png', help='where to draw the pour')
    p.add_argument('--record', metavar='FOLDER', help='record each pour to a bag in FOLDER')
    p.add_argument(
        '--pours', type=int, default=1, help='pour N times, to targets spread +-50 %% around'
    )


def main(args):
    from ._args import set_threads

    set_threads(1)
    records = run_demo(args.container, args.target, args.png, record=args.record, pours=args.pours)
    failed = [
        f'{i}: {r.final_state}'
        for i, r in enumerate(records, 1)
        if not r.final_state.startswith('DONE')
    ]
    if failed:
        raise RuntimeError(f'{len(failed)} of {len(records)} pours did not end DONE ({failed})')
