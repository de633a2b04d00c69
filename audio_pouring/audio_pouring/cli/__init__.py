# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The `audio-pouring` command: one module per verb, each with add_arguments and main."""

import argparse
from importlib import metadata
import sys

from . import demo
from . import ensemble
from . import estimate
from . import evaluate
from . import finetune
from . import report
from . import score_bags
from . import score_real
from . import train
from ..core.help_format import HelpFormatter

VERBS = {
    'train': train,
    'finetune': finetune,
    'evaluate': evaluate,
    'score-bags': score_bags,
    'score-real': score_real,
    'estimate': estimate,
    'demo': demo,
    'ensemble': ensemble,
    'report': report,
}


def version() -> str:
    try:
        return metadata.version('audio_pouring')
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return 'not installed'


def build_parser():
    p = argparse.ArgumentParser(prog='audio-pouring', description=__doc__.split(':')[0])
    p.add_argument('--version', action='version', version=f'%(prog)s {version()}')
    sub = p.add_subparsers(dest='command', required=True)
    for name, verb in VERBS.items():
        verb.add_arguments(sub.add_parser(
            name, help=verb.HELP, description=verb.__doc__, formatter_class=HelpFormatter
        ))
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        VERBS[args.command].main(args)
    except (OSError, ValueError, RuntimeError, TimeoutError) as exc:  # (a folder for a file)
        print(f'audio-pouring {args.command}: error: {exc}', file=sys.stderr)
        return 2
    return 0
