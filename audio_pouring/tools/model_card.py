# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Write models/MODEL_CARD.md.

From the model files themselves, the simulator's ranges and
bench/results/accuracy.json, so that it cannot drift.
"""

import json
from pathlib import Path

from audio_pouring.core.model import load_model
from audio_pouring.core.presence import HOLD_AFTER_FRAMES
from audio_pouring.core.presence import PRESENCE_HOLD
from audio_pouring.sim.dataset import held_out_containers
from audio_pouring.sim.dataset import RANGES

MODELS = (
    ('lstm', 'pouringnet_lstm.pt', 'PouringNet (AudioLSTM)'),
    ('gru', 'audio_gru.pt', 'AudioGRU (paper baseline)'),
    ('fc', 'audio_fc.pt', 'AudioFC (paper baseline)'),
)


def _stages(trained: dict) -> list:
    """List a model's training records, first to last (one trained on from another has `init`)."""
    return (_stages(trained['init']) if trained.get('init') else []) + [trained]


REAL_MODEL = 'pouringnet_lstm_real.pt'


def _real_model(path: Path) -> list:
    """Return the card's section on the model fine-tuned on real pours, if it is there."""
    if not path.is_file():
        return []
    t = load_model(path).cfg.trained
    return [
        f'## PouringNet fine-tuned on real pours: `models/{path.name}`',
        '',
        f'- data: {t.get("real_data")}: {t.get("real_clips")} clips of '
        f'{len(t.get("real_containers", []))} containers ("The Sound of Water: Inferring '
        'Physical Properties from Pouring Liquids", Bagad, Tapaswi, Snoek, Zisserman; phone '
        'audio of water poured by hand), mixed with simulated pours as the shipped model was '
        'trained on',
        f'- reproduce: `{t.get("command")} --data ../shared/data/sow_train` from '
        '`models/pouringnet_lstm.pt`, '
        f'{t.get("minutes")} min on this 2-core CPU, on {t.get("date")}',
        '- held-out real containers: the README\'s "Real pours" table (`make bench`, '
        'bench/results/real.json); the simulated test set: '
        f'`python -m audio_pouring.learn.synth_check models/{path.name}`',
        '',
    ]


def _commands(trained: dict) -> str:
    return ' then '.join(f'`{s.get("command")}`' for s in _stages(trained))


def write_card(models_dir: Path, accuracy_json: Path = None) -> Path:
    acc = (
        json.loads(accuracy_json.read_text()) if accuracy_json and accuracy_json.is_file() else {}
    )
    lines = [
        '# Model card: the shipped models',
        '',
        'Written by `make bench` (tools/model_card.py) from the model files and '
        '`bench/results/accuracy.json`.',
        '',
    ]
    for kind, name, title in MODELS:
        path = models_dir / name
        if not path.is_file():
            continue
        cfg = load_model(path).cfg
        t = cfg.trained
        members = t.get('members') or [t]  # an ensemble's, or the one model's
        first = _stages(members[0])[0]
        if len(members) > 1:
            reproduce = (
                '`make train`: '
                + '; '.join(_commands(m) for m in members)
                + f'; then `{t.get("command")}`'
            )
            what = f'an ensemble of {len(members)} {cfg.kind} models (their mean)'
        else:
            reproduce = f'{_commands(t)} (`--out models/{name}`; or `make train`)'
            what = cfg.kind
        minutes = ' + '.join(str(s.get('minutes')) for m in members for s in _stages(m))
        lines += [
            f'## {title}: `models/{name}`',
            '',
            f'- reproduce: {reproduce}; seeds {first.get("train_seeds")}, '
            f'{first.get("train_clips")} simulated clips; '
            f'{minutes} min of training on this 2-core CPU',
            f'- trained on {t.get("date")}; {what}, hidden {cfg.hidden}, '
            f'head {cfg.head_hidden}; '
            f'H_a span {cfg.span_mm} mm',
            f'- DSP: {cfg.dsp.sample_rate} Hz, n_fft {cfg.dsp.n_fft}, hop {cfg.dsp.hop}, '
            f'dB floor {cfg.dsp.db_floor}; per-bin normalisation stored in the file',
            f'- inputs: 257 dB bins + mouth radius (optional); outputs: H_a, P(pour audible) '
            f'(a reading from {cfg.presence_threshold}, down to {PRESENCE_HOLD} once heard '
            f'{HOLD_AFTER_FRAMES} frames in a row)',
            '- validation (simulated, training distribution'
            + (', each member' if len(members) > 1 else '')
            + '): MAE '
            + ', '.join(str(m.get('val_mae_mm')) for m in members)
            + ' mm; within 2 mm '
            + ', '.join(str(m.get('val_within_2mm')) for m in members)
            + '; presence accuracy '
            + ', '.join(str(m.get('val_presence_acc')) for m in members),
        ]
        if kind in acc:
            a = acc[kind]
            lines.append(
                f'- held-out test set (unseen containers and seeds, streaming): MAE '
                f'{a["mae_mm"]:.2f} mm and {100 * a["within_2mm"]:.1f} % within 2 mm for '
                f'H_a 10-150 mm; MAE {a["tall_mae_mm"]:.2f} mm for 150-250 mm'
            )
        lines.append('')
    lines += ['## Training data ranges (audio_pouring/sim/dataset.py `RANGES`)', '']
    lines += [f'- {k}: {v}' for k, v in RANGES.items()]
    lines += [
        '',
        'Held-out test containers (never drawn in training): '
        + ', '.join(
            f'{c.name} ({c.height * 1e3:.0f} mm tall, mouth {c.mouth_radius * 1e3:.0f} mm)'
            for c in held_out_containers()
        ),
        '',
        'Limits: trained on simulated pours only (water-like liquid, a single stream); '
        'see the README for how it does on the one real recording.',
        '',
    ]
    lines += _real_model(models_dir / REAL_MODEL)
    out = models_dir / 'MODEL_CARD.md'
    out.write_text('\n'.join(lines))
    return out
