# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Score a model on recorded, scale-labelled pours."""

from ._args import figures_line
from ._args import output_file
from ._args import set_threads
from ._args import write_json
from ..resources import default_containers_file
from ..resources import default_model_path

HELP = 'score a model on recorded, scale-labelled pours'


def add_arguments(p):
    p.add_argument('bags', nargs='+', help='pour_recorder_node bags with a scale')
    p.add_argument('--model', default=str(default_model_path()), help='the model file')
    p.add_argument('--container', help="the bags' container (default: as recorded)")
    p.add_argument('--json', type=output_file, help='write the figures here')


def main(args):
    from ..bags.recorded_pour import load_pour
    from ..core.containers import load_containers
    from ..core.model import load_model
    from ..learn.finetune import score

    set_threads(1)
    mean, per_bag = score(
        load_model(args.model),
        [load_pour(b) for b in args.bags],
        load_containers(default_containers_file()),
        args.container,
    )
    scored = [r for r in per_bag if 'skipped' not in r]
    for row in per_bag:
        print(figures_line(row))
    if not scored:  # (it printed '0 pours' and succeeded)
        raise ValueError('no pour of these bags could be scored (each skipped, above)')
    print(f'{args.model}: {len(scored)} pours, mean |H_a error| (mm): {figures_line(mean)}')
    if args.json:
        write_json(args.json, {'mean': mean, 'pours': per_bag})
