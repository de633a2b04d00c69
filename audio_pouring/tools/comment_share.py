# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Comment and docstring lines as a share of the non-blank lines of Python files.

`python -m tools.comment_share audio_pouring/core` prints it per file and in all,
as the layout review measured it: a line counts when it is a comment of its own or
part of a docstring; a code line with a trailing comment counts as code.
"""

import argparse
import ast
import io
from pathlib import Path
import tokenize


def commentary_lines(source: str):
    """Return (comment or docstring lines, non-blank lines) of a module's source."""
    lines = source.split('\n')
    nonblank = {i for i, line in enumerate(lines, 1) if line.strip()}
    said = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                if isinstance(first.value.value, str):
                    said.update(range(first.lineno, first.end_lineno + 1))
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT and lines[tok.start[0] - 1].lstrip().startswith('#'):
            said.add(tok.start[0])
    return len(said & nonblank), len(nonblank)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('paths', nargs='+', help='Python files or folders')
    args = ap.parse_args(argv)
    files = sorted(
        f for p in map(Path, args.paths) for f in ([p] if p.is_file() else p.rglob('*.py'))
    )
    said_all = lines_all = 0
    for f in files:
        said, lines = commentary_lines(f.read_text())
        said_all, lines_all = said_all + said, lines_all + lines
        print(f'{said / max(lines, 1):.3f}  {f}')
    print(f'{said_all / max(lines_all, 1):.3f}  all ({said_all} of {lines_all} lines)')


if __name__ == '__main__':
    main()
