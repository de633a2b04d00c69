# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Where the shipped config, models and message definitions are: the source tree, or share/."""

from pathlib import Path
import sys

SOURCE_ROOT = Path(__file__).resolve().parent.parent


def share_file(*parts, package='audio_pouring') -> Path:
    """Return a file of package's share/ (the repository's package folders are its source)."""
    candidates = [
        SOURCE_ROOT.parent.joinpath(package, *parts),
        Path(sys.prefix, 'share', package, *parts),
    ]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(package), *parts))
    except Exception:  # no ament index (a plain venv): the other candidates decide
        pass
    for c in candidates:
        if c.is_file():
            return c
    return candidates[0]


def default_model_path() -> Path:
    return share_file('models', 'pouringnet_lstm.pt')


def real_model_path() -> Path:
    """Return the model for real audio: the default fine-tuned on real pours (MODEL_CARD.md)."""
    return share_file('models', 'pouringnet_lstm_real.pt')


def default_containers_file() -> Path:
    return share_file('config', 'containers.yaml')


def fastdds_loopback_profile() -> Path:
    return share_file('config', 'fastdds_loopback.xml')
