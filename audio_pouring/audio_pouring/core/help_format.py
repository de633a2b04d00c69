# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The --help of every command here: each option's default where it has one."""

import argparse


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """--help with each option's default where it has one a user could pass."""

    def _get_help_string(self, action):
        text = action.help or ''
        if action.required or any(action.default is v for v in (None, False, argparse.SUPPRESS)):
            return text  # (a default that a function supplies is said in the option's help)
        if '(default' in text or not action.option_strings:
            return text
        return f'{text} (default: %(default)s)'.strip()
