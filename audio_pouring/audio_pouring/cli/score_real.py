# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Score a model on real pours laid out as Sound of Water's clips (clips.csv + audio/)."""

from ._args import output_file
from ._args import set_threads
from ._args import share
from ._args import write_json
from ..core.fusion import REAL_TRACKER_WEIGHT
from ..resources import real_model_path

HELP = 'score a model on real pours with a weak label (clips.csv + audio/)'


def add_arguments(p):
    p.add_argument('data', help='a folder with clips.csv and audio/, as ../shared/data/sow_train')
    p.add_argument(
        '--model', default=str(real_model_path()), help='the model (default: the real-audio one)'
    )
    p.add_argument('--folds', help='a folder with folds.json: each container read by its model')
    p.add_argument(
        '--tracker-weight', type=share, default=REAL_TRACKER_WEIGHT,
        help="the resonance tracker's share in the reading, as inference_node's tracker_weight "
        '(default: %(default)s, the real-robot setting; 0: the network alone)',
    )
    p.add_argument('--json', type=output_file, help='write the score here')


def main(args):
    from ..learn import real_score
    from ..core.model import load_model

    set_threads(1)
    model = None if args.folds else load_model(args.model)
    s = real_score.score(model, args.data, args.folds, tracker_weight=args.tracker_weight)
    print(real_score.table(s))
    if args.json:
        write_json(args.json, s)
