"""Run the streaming estimator over a recording."""

from pathlib import Path
import sys

from ._args import mouth_radius_m
from ._args import set_threads
from ..resources import default_model_path

HELP = 'run the streaming estimator over a recording'


def add_arguments(p):
    p.add_argument('recording', help='a WAV/FLAC/OGG file, any common rate, mono or stereo')
    p.add_argument('--csv', required=True)
    p.add_argument('--plot', help='write a PNG of spectrogram and H_a')
    p.add_argument('--model', default=str(default_model_path()))
    p.add_argument(
        '--mouth-radius',
        type=mouth_radius_m,
        help='container mouth radius (m): adds the physics estimate',
    )


def main(args):
    import soundfile

    from ..analysis.estimate import estimate
    from ..analysis.estimate import plot
    from ..analysis.estimate import write_csv
    from ..core.dsp import band_limit_warning

    set_threads(1)
    readings, frames, cfg = estimate(args.recording, args.model, args.mouth_radius)
    rate = soundfile.info(str(args.recording)).samplerate
    warning = band_limit_warning(rate, cfg.dsp.sample_rate)
    if warning:
        print(f'warning: {args.recording}: {warning}', file=sys.stderr)
    write_csv(readings, args.csv)
    n = sum(r.air_column_mm is not None for r in readings)
    print(f'{args.recording}: {len(readings)} frames, {n} with a reading -> {args.csv}')
    if args.plot:
        plot(readings, frames, cfg, args.plot, title=Path(args.recording).name)
        print(f'plot -> {args.plot}')
