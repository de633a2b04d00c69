"""Score a model on real pours laid out as Sound of Water's clips (clips.csv + audio/)."""

import json
from pathlib import Path

from ._args import set_threads
from ..resources import default_model_path

HELP = 'score a model on real pours with a weak label (clips.csv + audio/)'


def add_arguments(p):
    p.add_argument('data', help='a folder with clips.csv and audio/, as ../shared/data/sow_train')
    p.add_argument('--model', default=str(default_model_path()))
    p.add_argument('--folds', help='a folder with folds.json: each container read by its model')
    p.add_argument('--json', help='write the score here')


def main(args):
    from ..learn import real_score
    from ..core.model import load_model

    set_threads(1)
    model = None if args.folds else load_model(args.model)
    s = real_score.score(model, args.data, args.folds)
    print(real_score.table(s))
    if args.json:
        Path(args.json).write_text(json.dumps(s, indent=1))
