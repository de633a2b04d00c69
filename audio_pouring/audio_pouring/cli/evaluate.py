# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Score models on the held-out synthetic test set."""

from ._args import output_file
from ._args import set_threads
from ..resources import default_model_path

HELP = 'score models on the held-out synthetic test set'


def add_arguments(p):
    p.add_argument('--model', default=str(default_model_path()), help='the LSTM model')
    p.add_argument('--gru', help='an AudioGRU model to compare')
    p.add_argument('--fc', help='an AudioFC model to compare')
    p.add_argument('--json', type=output_file, help='write the figures here')


def main(args):
    from ..learn.evaluate import evaluate

    set_threads(1)
    models = {k: v for k, v in (('lstm', args.model), ('gru', args.gru), ('fc', args.fc)) if v}
    evaluate(models, out=args.json)
