"""`make bench`: the figures the README quotes, each written by this command.

- bench/results/perception.json: the per-hop cost of the streaming path
  (resample one hop of 44.1 kHz audio + one STFT frame + one model step, one
  thread) against the paper's loop in the same run (every decision: resample
  the last 4 s, STFT all of it, run the LSTM over all 251 frames from zero).
- bench/results/accuracy.json: `audio-pouring evaluate` on the shipped models.
"""
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402
import torch  # noqa: E402
from scipy import signal  # noqa: E402

from .config_paths import default_model_path  # noqa: E402
from .core.dsp import DspConfig, Resampler, StftFramer, spectrogram_db  # noqa: E402
from .core.model import StreamingModel, load_model  # noqa: E402

RESULTS = Path(__file__).resolve().parent.parent / 'bench' / 'results'
RATE = 44100


def _pct(ms):
    return {'p50': float(np.percentile(ms, 50)), 'p99': float(np.percentile(ms, 99))}


def perception(model, n_hops=3000, n_paper=150, rng=np.random.default_rng(0)):
    torch.set_num_threads(1)
    audio = 0.05 * rng.standard_normal(RATE * 60)
    resampler, framer, net = Resampler(RATE), StftFramer(model.cfg.dsp), StreamingModel(model)
    hop_in = model.cfg.dsp.hop * RATE / model.cfg.dsp.sample_rate  # 705.6 samples
    per_hop, pos = [], 0
    for k in range(n_hops + 50):
        end = int(round((k + 1) * hop_in))
        chunk = audio[pos:end]
        pos = end
        t0 = time.perf_counter()
        for frame in framer.push(resampler.push(chunk)):
            net.step(frame)
        dt = (time.perf_counter() - t0) * 1e3
        if k >= 50:  # the first hops only fill the window
            per_hop.append(dt)
    paper = []
    window = 4 * RATE
    with torch.no_grad():
        for k in range(n_paper):
            start = (k * 7919) % (len(audio) - window)
            t0 = time.perf_counter()
            x16 = signal.resample_poly(audio[start:start + window], 160, 441)
            # centred frames as librosa's default makes them: 4 s -> 251 frames
            x16 = np.pad(x16, model.cfg.dsp.n_fft // 2)
            frames = spectrogram_db(x16, model.cfg.dsp)
            model(torch.from_numpy(frames)[None])
            paper.append((time.perf_counter() - t0) * 1e3)
    res = {'per_hop_ms': _pct(per_hop), 'paper_loop_ms': _pct(paper),
           'frames_per_paper_decision': int(len(frames)), 'hop_ms': 1e3 * model.cfg.dsp.hop_s,
           'input_rate_hz': RATE, 'threads': 1}
    res['speedup_p50'] = res['paper_loop_ms']['p50'] / res['per_hop_ms']['p50']
    return res


def main(argv=None):
    RESULTS.mkdir(parents=True, exist_ok=True)
    model_path = default_model_path()
    model = load_model(model_path, DspConfig())
    res = perception(model)
    (RESULTS / 'perception.json').write_text(json.dumps(res, indent=2))
    print(f"per hop: p50 {res['per_hop_ms']['p50']:.3f} ms, p99 {res['per_hop_ms']['p99']:.3f} ms; "
          f"paper loop: p50 {res['paper_loop_ms']['p50']:.2f} ms, p99 {res['paper_loop_ms']['p99']:.2f} ms; "
          f"speedup (p50) {res['speedup_p50']:.1f}x")
    from .evaluate import evaluate
    models = {'lstm': model_path}
    for kind, name in (('gru', 'audio_gru.pt'), ('fc', 'audio_fc.pt')):
        if (model_path.parent / name).is_file():
            models[kind] = model_path.parent / name
    evaluate(models, out=RESULTS / 'accuracy.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
