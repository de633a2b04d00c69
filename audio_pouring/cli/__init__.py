"""The `audio-pouring` command: train, evaluate, estimate, demo, report."""

import argparse
import os
from pathlib import Path
import sys

from ..resources import default_model_path


def _threads(n):
    # torch and OpenBLAS each default to all cores and fight over two.
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    import torch

    torch.set_num_threads(n)


def mouth_radius_m(text) -> float:
    from ..core.containers import MAX_RADIUS_M

    r = float(text)
    if not 0.0 < r <= MAX_RADIUS_M:
        raise argparse.ArgumentTypeError(
            f'{text}: a mouth radius in metres, 0 .. {MAX_RADIUS_M:g} (is this millimetres?)'
        )
    return r


# train's options that only one of its two jobs takes (the rest both do)
TRAINING_ONLY = ('kind', 'tilting', 'dribble')
FINE_TUNING_ARGS = ('held_out', 'hold_out_every', 'synthetic', 'synthetic_clips', 'container')
FINE_TUNING_ONLY = FINE_TUNING_ARGS + ('json',)


def _given(a, names):
    """Return the options given on the command line, for a function with its own defaults."""
    return {n: getattr(a, n) for n in names if getattr(a, n) is not None}


def _refuse(a, names, why):
    given = _given(a, names)
    if given:
        flags = ', '.join('--' + n.replace('_', '-') for n in given)
        raise ValueError(f'{flags}: {why}')


def cmd_train(a):
    _threads(a.threads)
    if a.bags:
        from ..learn.finetune import finetune

        if not a.init:
            raise ValueError('--bags fine-tunes a model: give it with --init')
        _refuse(a, TRAINING_ONLY, 'only for training on simulated pours (without --bags)')
        res = finetune(
            a.init,
            a.bags,
            a.out,
            seed=a.seed,
            **_given(a, ('steps', 'batch', 'lr') + FINE_TUNING_ARGS),
        )
        if a.json:
            import json

            Path(a.json).write_text(json.dumps(res, indent=1))
        for k, v in res['before'].items():
            print(
                f'held-out mean |H_a error| {k}: {v:.2f} -> {res["after"][k]:.2f} mm '
                f'({res["after"][k] - v:+.2f} mm)'
            )
        return
    from ..learn.train import train

    _refuse(a, FINE_TUNING_ONLY, 'only for fine-tuning on recorded pours (with --bags)')
    train(
        seed=a.seed,
        out=a.out,
        threads=a.threads,
        init=a.init,
        **_given(a, ('steps', 'batch', 'lr') + TRAINING_ONLY),
    )


def cmd_ensemble(a):
    import datetime

    from ..core.model import ensemble
    from ..core.model import load_model
    from ..core.model import save_model

    if len(a.models) < 2:
        raise ValueError('an ensemble needs two or more model files')
    trained = {
        'command': 'audio-pouring ensemble ' + ' '.join(Path(m).name for m in a.models),
        'date': datetime.date.today().isoformat(),
    }
    model = ensemble([load_model(m) for m in a.models], trained)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    save_model(model, a.out)
    print(f'{a.out}: {len(model.members)} x {model.cfg.kind}')


def cmd_evaluate(a):
    _threads(1)
    if a.bags:
        from ..bags.recorded_pour import load_pour
        from ..core.containers import load_containers
        from ..core.model import load_model
        from ..learn.finetune import score
        from ..resources import default_containers_file

        mean, per_bag = score(
            load_model(a.model),
            [load_pour(b) for b in a.bags],
            load_containers(default_containers_file()),
            a.container,
        )
        for row in per_bag:
            print(row)
        print(f'{a.model}: {len(per_bag)} pours, mean |H_a error| {mean}')
        if a.json:
            import json

            Path(a.json).write_text(json.dumps({'mean': mean, 'pours': per_bag}, indent=1))
        return
    from ..learn.evaluate import evaluate

    models = {k: v for k, v in (('lstm', a.model), ('gru', a.gru), ('fc', a.fc)) if v}
    evaluate(models, out=a.json)


def cmd_estimate(a):
    _threads(1)
    import soundfile

    from ..analysis.estimate import estimate
    from ..analysis.estimate import plot
    from ..analysis.estimate import write_csv
    from ..core.dsp import band_limit_warning

    readings, frames, cfg = estimate(a.recording, a.model, a.mouth_radius)
    warning = band_limit_warning(soundfile.info(str(a.recording)).samplerate, cfg.dsp.sample_rate)
    if warning:
        print(f'warning: {a.recording}: {warning}', file=sys.stderr)
    write_csv(readings, a.csv)
    n = sum(r.air_column_mm is not None for r in readings)
    print(f'{a.recording}: {len(readings)} frames, {n} with a reading -> {a.csv}')
    if a.plot:
        plot(readings, frames, cfg, a.plot, title=Path(a.recording).name)
        print(f'plot -> {a.plot}')


def cmd_demo(a):
    _threads(1)
    from .demo import run_demo

    records = run_demo(a.container, a.target, a.png, record=a.record, pours=a.pours)
    failed = [
        f'{i}: {r.final_state}'
        for i, r in enumerate(records, 1)
        if not r.final_state.startswith('DONE')
    ]
    if failed:
        raise RuntimeError(f'{len(failed)} of {len(records)} pours did not end DONE ({failed})')


def cmd_report(a):
    from ..analysis.report import report

    if a.summary:
        if a.output:
            raise ValueError("--summary prints a table; -o PNG is for one pour's plot")
        print(report(a.bags, summary=True, containers_file=a.containers))
        return
    if len(a.bags) != 1 or not a.output:
        raise ValueError('one BAG and -o PNG, or --summary over any number of bags')
    s = report(a.bags, a.output, containers_file=a.containers)
    print(', '.join(f'{k} {v:.2f}' if isinstance(v, float) else f'{k} {v}' for k, v in s.items()))
    print(f'plot -> {a.output}')


def build_parser():
    p = argparse.ArgumentParser(prog='audio-pouring', description=__doc__)
    sub = p.add_subparsers(dest='command', required=True)
    t = sub.add_parser('train', help='train a model on simulated pours')
    t.add_argument('--kind', choices=['lstm', 'gru', 'fc'], help='(default lstm)')
    t.add_argument('--steps', type=int, help='(default 12000; with --bags 400)')
    t.add_argument('--batch', type=int, help='clips per step (default 32; with --bags 16)')
    t.add_argument('--seed', type=int, default=0)
    t.add_argument('--threads', type=int, default=2)
    t.add_argument('--out', required=True, help='where to save the model (.pt)')
    t.add_argument('--bags', nargs='+', help='fine-tune on these recorded, scale-labelled pours')
    t.add_argument(
        '--init', help='the model to fine-tune on --bags, or without --bags to go on training'
    )
    t.add_argument(
        '--tilting',
        type=int,
        metavar='N',
        help='add N tilting pours (flow rising to the stop, as a robot pours) to the clips',
    )
    t.add_argument(
        '--dribble',
        type=int,
        metavar='N',
        help='add N pours whose end breaks into drops (labelled "no reading") to the clips',
    )
    t.add_argument('--lr', type=float, help='peak learning rate (default 2e-3; with --bags 3e-4)')
    t.add_argument(
        '--held-out', nargs='+', help='bags to score on (default: the last quarter of --bags)'
    )
    t.add_argument(
        '--hold-out-every', type=int, metavar='N', help='score on every N-th bag instead'
    )
    t.add_argument(
        '--synthetic', type=float, help='share of each batch from the simulator (default 0)'
    )
    t.add_argument(
        '--synthetic-clips',
        type=int,
        help='how many simulated training clips --synthetic draws from (default 400)',
    )
    t.add_argument('--container', help="the bags' container (default: as recorded)")
    t.add_argument('--json', help='with --bags: write the before/after scores here')
    t.set_defaults(func=cmd_train)
    e = sub.add_parser('evaluate', help='score models on the held-out synthetic test set')
    e.add_argument('--model', default=str(default_model_path()), help='the LSTM model')
    e.add_argument('--gru', help='an AudioGRU model to compare')
    e.add_argument('--fc', help='an AudioFC model to compare')
    e.add_argument('--json', help='write the figures here')
    e.add_argument('--bags', nargs='+', help='score --model on recorded, scale-labelled pours')
    e.add_argument('--container', help="the bags' container (default: as recorded)")
    e.set_defaults(func=cmd_evaluate)
    s = sub.add_parser('estimate', help='run the streaming estimator over a recording')
    s.add_argument('recording', help='a WAV/FLAC/OGG file, any common rate, mono or stereo')
    s.add_argument('--csv', required=True)
    s.add_argument('--plot', help='write a PNG of spectrogram and H_a')
    s.add_argument('--model', default=str(default_model_path()))
    s.add_argument(
        '--mouth-radius',
        type=mouth_radius_m,
        help='container mouth radius (m): adds the physics estimate',
    )
    s.set_defaults(func=cmd_estimate)
    d = sub.add_parser('demo', help='the simulated closed-loop pour, every node its own process')
    d.add_argument('--container', default='glass')
    d.add_argument('--target', type=float, default=0.05, help='target air column H_a (m)')
    d.add_argument('--png', default='pour_demo.png')
    d.add_argument('--record', metavar='FOLDER', help='record each pour to a bag in FOLDER')
    d.add_argument(
        '--pours', type=int, default=1, help='pour N times, to targets spread +-50 %% around'
    )
    d.set_defaults(func=cmd_demo)
    n = sub.add_parser(
        'ensemble', help='combine models trained from different seeds into one model file'
    )
    n.add_argument('models', nargs='+', help='model files of one config (.pt)')
    n.add_argument('--out', required=True, help='where to save the ensemble (.pt)')
    n.set_defaults(func=cmd_ensemble)
    r = sub.add_parser('report', help='plot a recorded pour, or tabulate many (--summary)')
    r.add_argument('bags', nargs='+', help='pour_recorder_node bags')
    r.add_argument('-o', '--output', help='PNG for one pour')
    r.add_argument('--summary', action='store_true', help='per-bag and per-container table')
    r.add_argument('--containers', help='container profiles YAML (default: the shipped one)')
    r.set_defaults(func=cmd_report)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (FileNotFoundError, ValueError, RuntimeError, TimeoutError) as exc:
        print(f'audio-pouring {args.command}: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
