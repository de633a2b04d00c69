# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Train a model on simulated pours."""

from ._args import count
from ._args import given
from ._args import output_file
from ._args import set_threads

HELP = 'train a model on simulated pours'
OPTIONAL = ('steps', 'batch', 'lr', 'kind', 'tilting', 'dribble')


def add_arguments(p):
    p.add_argument('--kind', choices=['lstm', 'gru', 'fc'], help='(default lstm)')
    p.add_argument('--steps', type=count, help='(default 12000)')
    p.add_argument('--batch', type=count, help='clips per step (default 32)')
    p.add_argument('--seed', type=int, default=0, help='random seed')
    p.add_argument('--threads', type=count, default=2, help='torch threads')
    p.add_argument('--out', required=True, type=output_file, help='where to save the model (.pt)')
    p.add_argument('--init', help='a model to go on training')
    p.add_argument(
        '--tilting',
        type=int,
        metavar='N',
        help='add N tilting pours (flow rising to the stop, as a robot pours) to the clips '
        '(default 0)',
    )
    p.add_argument(
        '--dribble',
        type=int,
        metavar='N',
        help='add N pours whose end breaks into drops (labelled "no reading") to the clips '
        '(default 0)',
    )
    p.add_argument('--lr', type=float, help='peak learning rate (default 2e-3)')


def main(args):
    from ..learn import train

    set_threads(args.threads)
    train.train(
        seed=args.seed, out=args.out, threads=args.threads, init=args.init, **given(args, OPTIONAL)
    )
