# Target container profiles: inner (height, radius) points in metres from the
# inside bottom to the mouth, joined by straight lines (audio_pouring.core.containers).
# The model was trained on mouth radii 20-45 mm (bottle necks 12-20 mm) and
# heights 60-260 mm (sim/dataset.py RANGES); profiles marked "unseen" are outside.
# Optional `calibration: [[grams, air_column_m], ...]` (>= 3 pairs, e.g. ~15 read
# off a kitchen scale while filling) turns scale readings into H_a by a fitted
# quadratic instead of through the profile.
containers:
  glass:            # a straight drinking glass
    profile: [[0.0, 0.030], [0.120, 0.030]]
  tapered_cup:      # a plastic cup, wider at the mouth
    profile: [[0.0, 0.024], [0.110, 0.036]]
  mug:
    profile: [[0.0, 0.039], [0.045, 0.041], [0.095, 0.040]]
  tall_glass:       # a tall, narrow glass: inside the training geometry, it fills fast
    profile: [[0.0, 0.024], [0.240, 0.024]]
  wide_jar:         # unseen: mouth radius 50 mm
    profile: [[0.0, 0.050], [0.130, 0.050]]
  tall_vase:        # unseen: mouth radius 18 mm, 240 mm tall
    profile: [[0.0, 0.018], [0.240, 0.018]]
