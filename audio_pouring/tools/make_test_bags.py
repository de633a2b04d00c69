# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The recorded test pours under test/data: how they are rendered and written.

`python -m tools.make_test_bags test/data` rewrites them; the replay and mic
tests and the mic benchmark render the same pours.
"""

from pathlib import Path
import shutil

from audio_pouring.bags.reader import write_sim_bag
from audio_pouring.core.containers import load_containers
from audio_pouring.resources import default_containers_file
from audio_pouring.sim.dataset import random_acoustics
from audio_pouring.sim.pour import ML
from audio_pouring.sim.pour import PourProfile
from audio_pouring.sim.synth import render_pour
from audio_pouring.sim.synth import Room
import numpy as np

# The recorded pours under test/data: (file, container, seed). One container
# inside the training geometry, one outside it.
TEST_BAGS = (('pour_glass', 'glass', 11), ('pour_tall_vase', 'tall_vase', 12))


def render_test_pour(name):
    """Render one of TEST_BAGS' pours: (sim.synth.Clip, container name)."""
    _, cname, seed = next(b for b in TEST_BAGS if b[0] == name)
    c = load_containers(default_containers_file())[cname]
    rng = np.random.default_rng(seed)
    profile = PourProfile(0.6, 3.5, 30 * ML, 0.3, 0.3, 0.1, initial_volume_m3=0.2 * c.capacity)
    room = Room(noise={'fan': -35.0, 'hum': -40.0})
    return render_pour(c, profile, random_acoustics(rng), room, 5.5, 44100, rng), cname


def write_test_bags(folder):
    """Render and record the pours the replay tests play back."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, _, _ in TEST_BAGS:
        clip, _ = render_test_pour(name)
        out = folder / name
        if out.exists():
            shutil.rmtree(out)
        write_sim_bag(out, clip)
        print(f'wrote {out}')


if __name__ == '__main__':
    import sys

    write_test_bags(sys.argv[1] if len(sys.argv) > 1 else 'test/data')
