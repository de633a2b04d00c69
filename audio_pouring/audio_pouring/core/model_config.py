# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
A model's configuration, and reading it from a model file without torch.

pour_controller_node needs only the span of H_a the model was trained on, to
validate its target, not torch. A model file is torch.save's zip archive, whose
data.pkl holds the config as plain Python values beside references to the
tensors; `read_model_config` unpickles it with the tensors left out, and
refuses anything else a pickle could name.
"""

import collections
from dataclasses import asdict
from dataclasses import dataclass
from dataclasses import field
from pathlib import Path
import pickle
import zipfile

from .dsp_config import DspConfig

CONFIG_VERSION = 1
KINDS = ('lstm', 'gru', 'fc')


class ModelConfigError(ValueError):
    """A model file that this code cannot run as it is configured."""


@dataclass(frozen=True)
class ModelConfig:
    kind: str = 'lstm'
    hidden: int = 256
    head_hidden: int = 128
    dsp: DspConfig = DspConfig()
    norm_mean: tuple = ()  # per-bin dB mean of the training set
    norm_std: tuple = ()  # per-bin dB std
    # Output unit 0 is (H_a - offset) / scale: 10 mm keeps the H_a loss comparable to
    # the presence loss when errors are ~1 mm.
    ha_offset_mm: float = 125.0
    ha_scale_mm: float = 10.0
    span_mm: tuple = (5.0, 260.0)  # H_a range the model was trained on
    presence_threshold: float = 0.5
    radius_ref_m: float = 0.03  # mouth radius input is (R - ref) / scale
    radius_scale_m: float = 0.01
    trained: dict = field(default_factory=dict)  # provenance: command, date, data ranges
    version: int = CONFIG_VERSION

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ModelConfigError(f'unknown model kind {self.kind!r}; expected one of {KINDS}')

    @property
    def span_m(self) -> tuple:
        """The H_a range the model was trained on, in m: where a target can be heard."""
        return tuple(v / 1000.0 for v in self.span_mm)

    def to_dict(self) -> dict:
        d = asdict(self)
        d['dsp'] = self.dsp.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> 'ModelConfig':
        d = dict(d)
        if d.get('version') != CONFIG_VERSION:
            raise ModelConfigError(
                f'model config version {d.get("version")!r} is not supported '
                f'(this code reads {CONFIG_VERSION})'
            )
        d['dsp'] = DspConfig(**d['dsp'])
        d['norm_mean'] = tuple(d['norm_mean'])
        d['norm_std'] = tuple(d['norm_std'])
        d['span_mm'] = tuple(d['span_mm'])
        return cls(**d)


class _Unread:
    """Stands in for a tensor, its storage or its rebuilding: the config needs none."""

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        pass


class _ConfigUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) == ('collections', 'OrderedDict'):  # a state_dict
            return collections.OrderedDict
        if module == 'torch' or module.startswith('torch.'):
            return _Unread
        raise pickle.UnpicklingError(f'it names {module}.{name}')

    def persistent_load(self, pid):
        return None  # a tensor's storage, in the archive's data/ folder


def model_file(path) -> Path:
    """Return path as a Path, or raise FileNotFoundError saying why it is no model file."""
    path = Path(path)
    if path.is_dir():
        raise FileNotFoundError(f'{path} is a folder, not a model file')
    if not path.is_file():
        raise FileNotFoundError(f'model file not found: {path}')
    return path


def read_model_config(path) -> ModelConfig:
    """Read the ModelConfig stored in a model file (save_model's) without torch."""
    path = model_file(path)
    try:
        with zipfile.ZipFile(path) as archive:
            (pkl,) = [n for n in archive.namelist() if n.endswith('/data.pkl')]
            with archive.open(pkl) as f:
                blob = _ConfigUnpickler(f).load()
        return ModelConfig.from_dict(blob['config'])
    except ModelConfigError:
        raise
    except Exception as exc:  # not a zip, no single data.pkl, a pickled module, no config
        raise ModelConfigError(f'{path} is not an audio_pouring model file: {exc!r}') from exc
