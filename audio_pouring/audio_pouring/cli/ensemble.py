# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Combine models trained from different seeds into one model file."""

import datetime
from pathlib import Path

from ._args import output_file

HELP = 'combine models trained from different seeds into one model file'


def add_arguments(p):
    p.add_argument('models', nargs='+', help='model files of one config (.pt)')
    p.add_argument(
        '--out', required=True, type=output_file, help='where to save the ensemble (.pt)'
    )


def main(args):
    from ..core.model import ensemble
    from ..core.model import load_model
    from ..core.model import save_model

    if len(args.models) < 2:
        raise ValueError('an ensemble needs two or more model files')
    trained = {
        'command': 'audio-pouring ensemble ' + ' '.join(Path(m).name for m in args.models),
        'date': datetime.date.today().isoformat(),
    }
    model = ensemble([load_model(m) for m in args.models], trained)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    save_model(model, args.out)
    print(f'{args.out}: {len(model.members)} x {model.cfg.kind}')
