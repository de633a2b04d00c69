# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Fine-tune a model on recorded, scale-labelled pours."""

from ._args import count
from ._args import given
from ._args import output_file
from ._args import set_threads
from ._args import write_json

HELP = 'fine-tune a model on recorded, scale-labelled pours'
OPTIONAL = (
    'steps', 'batch', 'lr', 'held_out', 'hold_out_every', 'synthetic', 'synthetic_clips',
    'container',
)


def add_arguments(p):
    p.add_argument('bags', nargs='+', help='pour_recorder_node bags with a scale')
    p.add_argument('--init', required=True, help='the model to fine-tune')
    p.add_argument('--out', required=True, type=output_file, help='where to save the model (.pt)')
    p.add_argument('--steps', type=count, help='(default 400)')
    p.add_argument('--batch', type=count, help='clips per step (default 16)')
    p.add_argument('--lr', type=float, help='peak learning rate (default 3e-4)')
    p.add_argument('--seed', type=int, default=0, help='random seed')
    p.add_argument('--threads', type=count, default=2, help='torch threads')
    p.add_argument('--held-out', nargs='+', help='bags to score on (default: the last quarter)')
    p.add_argument('--hold-out-every', type=int, metavar='N', help='score on every N-th bag')
    p.add_argument('--synthetic', type=float, help='share of each batch simulated (default 0)')
    p.add_argument(
        '--synthetic-clips',
        type=int,
        help='how many simulated training clips --synthetic draws from (default 400)',
    )
    p.add_argument('--container', help="the bags' container (default: as recorded)")
    p.add_argument('--json', type=output_file, help='write the before/after scores here')


def main(args):
    from ..learn import finetune

    set_threads(args.threads)
    res = finetune.finetune(
        args.init, args.bags, args.out, seed=args.seed, **given(args, OPTIONAL)
    )
    if args.json:
        write_json(args.json, res)
    for k, v in res['before'].items():
        print(
            f'held-out mean |H_a error| {k}: {v:.2f} -> {res["after"][k]:.2f} mm '
            f'({res["after"][k] - v:+.2f} mm)'
        )
