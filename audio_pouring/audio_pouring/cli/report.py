# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Plot a recorded pour, or tabulate many."""

from ._args import figures_line
from ._args import output_file

HELP = 'plot a recorded pour, or tabulate many (--summary)'


def add_arguments(p):
    p.add_argument('bags', nargs='+', help='pour_recorder_node bags')
    p.add_argument('-o', '--output', type=output_file, help='PNG for one pour')
    p.add_argument('--summary', action='store_true', help='per-bag and per-container table')
    p.add_argument('--containers', help='container profiles YAML (default: the shipped one)')


def main(args):
    from ..analysis.report import report

    if args.summary:
        if args.output:
            raise ValueError("--summary prints a table; -o PNG is for one pour's plot")
        print(report(args.bags, summary=True, containers_file=args.containers))
        return
    if len(args.bags) != 1 or not args.output:
        raise ValueError('one BAG and -o PNG, or --summary over any number of bags')
    s = report(args.bags, args.output, containers_file=args.containers)
    print(figures_line(s))
    print(f'plot -> {args.output}')
