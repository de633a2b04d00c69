# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Run the streaming estimator over a recording."""

from pathlib import Path
import sys

import numpy as np

from ._args import mouth_radius_m
from ._args import output_file
from ._args import same_file
from ._args import set_threads
from ._args import share
from ..core.fusion import REAL_TRACKER_WEIGHT
from ..resources import default_model_path

HELP = 'run the streaming estimator over a recording'


def add_arguments(p):
    p.add_argument('recording', help='a WAV/FLAC/OGG file, any common rate, mono or stereo')
    p.add_argument(
        '--csv', required=True, type=output_file, help='where to write a row per frame'
    )
    p.add_argument('--plot', type=output_file, help='write a PNG of spectrogram and H_a')
    p.add_argument('--model', default=str(default_model_path()), help='the model file')
    p.add_argument(
        '--mouth-radius',
        type=mouth_radius_m,
        help='container mouth radius (m): adds the physics estimate',
    )
    p.add_argument(
        '--container',
        help='a profile of --containers-file, as inference_node is told it: its mouth, and '
        'the resonance tracker its height and taper (instead of --mouth-radius)',
    )
    p.add_argument(
        '--containers-file', help='container profiles YAML (default: the shipped ones)'
    )
    p.add_argument(
        '--tracker-weight', type=share, default=0.0,
        help="the tracker's share in the reading, as inference_node's tracker_weight (a real "
        f'robot: {REAL_TRACKER_WEIGHT}); needs --container',
    )


def main(args):
    from ..analysis.estimate import plot
    from ..analysis.estimate import recording_info
    from ..analysis.estimate import stream_readings
    from ..analysis.estimate import write_csv
    from ..core.dsp import band_limit_warning
    from ..core.model_config import read_model_config

    set_threads(1)
    container = None
    if args.container:
        from ..core.containers import load_containers
        from ..core.containers import unknown_container
        from ..resources import default_containers_file

        known = load_containers(args.containers_file or default_containers_file())
        reason = unknown_container(known, args.container)
        if reason:
            raise ValueError(reason)
        container = known[args.container]
    for out in (args.csv, args.plot):
        if out and same_file(out, args.recording):  # (it was emptied before it was read)
            raise ValueError(f'{out} is the recording: name another file to write')
    if args.tracker_weight and container is None:
        raise ValueError('--tracker-weight needs --container: the tracker reads its profile')
    if args.tracker_weight:
        from ..core.physics import ResonanceTracker

        unmodelled = ResonanceTracker.unmodelled(container)
        if unmodelled:
            print(f'warning: {unmodelled}: --tracker-weight ignored, the network alone',
                  file=sys.stderr)
    rate = recording_info(args.recording).samplerate
    cfg = read_model_config(args.model)
    warning = band_limit_warning(rate, cfg.dsp.sample_rate)
    if warning:
        print(f'warning: {args.recording}: {warning}', file=sys.stderr)
    readings, frames = [], []

    def kept(stream):  # a plot needs every frame: only then are they held
        for r, f in stream:
            readings.append(r)
            frames.append(f)
            yield r

    stream = stream_readings(
        args.recording, args.model, args.mouth_radius, container=container,
        tracker_weight=args.tracker_weight,
    )
    rows = kept(stream) if args.plot else (r for r, _ in stream)
    n, n_read = write_csv(rows, args.csv)
    print(f'{args.recording}: {n} frames, {n_read} with a reading -> {args.csv}')
    if args.plot:
        plot(readings, np.array(frames), cfg, args.plot, title=Path(args.recording).name)
        print(f'plot -> {args.plot}')
