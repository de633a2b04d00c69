# Two front doors: `make demo` (the simulated pour) and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: setup test bench demo train clean

PKG_FILES := setup.py setup.cfg package.xml $(shell find audio_pouring config models launch -type f -not -name '*.pyc' 2>/dev/null)

# Debian packages: PortAudio for sounddevice, PulseAudio for the virtual
# microphone that mic_node's tests and benchmark capture from. The simulated
# pour (make demo) needs neither.
SYSTEM_PACKAGES := libportaudio2 pulseaudio pulseaudio-utils libasound2-plugins

$(VENV)/.system: Makefile
	@missing=$$(for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else echo "missing Debian packages: sudo apt-get install $$missing" >&2; exit 1; fi; \
	fi
	mkdir -p $(VENV) && touch $@

$(VENV)/.deps: requirements.txt requirements-core.txt
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade 'pip<26' 'setuptools<80' wheel
	$(PY) -m pip install --quiet -r requirements.txt
	touch $@

# A real (not editable) install: it puts share/ and the lib/audio_pouring
# launchers that `ros2 run` needs in the venv. Tests import the source tree.
$(VENV)/.installed: $(VENV)/.deps $(PKG_FILES)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation --force-reinstall .
	touch $@

setup: $(VENV)/.installed

test: setup $(VENV)/.system
	$(PY) -m pytest -q test

bench: setup $(VENV)/.system
	$(PY) -m bench.run

demo: setup
	$(PY) -m audio_pouring.cli demo

# The shipped models (models/MODEL_CARD.md): PouringNet and the paper's two baselines.
# PouringNet is an ensemble of LSTMs, one per LSTM_MEMBERS entry "seed:tilting",
# their mean more accurate than either. Each member trains from its seed, then a
# second, gentler cycle (a quarter of the peak learning rate, sampler seed 10 + seed)
# with that many tilting pours among its clips, then a third (half that rate again,
# sampler seed 20 + seed) with DRIBBLE pours whose end breaks into drops. AudioGRU
# gets a third of the steps, for time. Run times and the variants tried:
# models/MODEL_CARD.md and docs/decisions.md.
TRAIN_STEPS ?= 12000
CYCLE2_STEPS ?= 4000
CYCLE2_LR ?= 5e-4
CYCLE3_STEPS ?= 2000
CYCLE3_LR ?= 2.5e-4
DRIBBLE ?= 600
BASELINE_STEPS ?= 4000
LSTM_MEMBERS ?= 0:0 1:600
MEMBERS := $(foreach m,$(LSTM_MEMBERS),build/members/pouringnet_lstm_seed$(firstword $(subst :, ,$(m)))_cycle3.pt)
train: setup
	for m in $(LSTM_MEMBERS); do s=$${m%%:*}; \
	  $(PY) -m audio_pouring.cli train --kind lstm --steps $(TRAIN_STEPS) --seed $$s \
	    --out build/members/pouringnet_lstm_seed$$s.pt || exit 1; \
	  $(PY) -m audio_pouring.cli train --init build/members/pouringnet_lstm_seed$$s.pt \
	    --steps $(CYCLE2_STEPS) --lr $(CYCLE2_LR) --seed 1$$s --tilting $${m##*:} \
	    --out build/members/pouringnet_lstm_seed$${s}_cycle2.pt || exit 1; \
	  $(PY) -m audio_pouring.cli train --init build/members/pouringnet_lstm_seed$${s}_cycle2.pt \
	    --steps $(CYCLE3_STEPS) --lr $(CYCLE3_LR) --seed 2$$s --tilting $${m##*:} \
	    --dribble $(DRIBBLE) --out build/members/pouringnet_lstm_seed$${s}_cycle3.pt || exit 1; \
	done
	$(PY) -m audio_pouring.cli ensemble $(MEMBERS) --out models/pouringnet_lstm.pt
	$(PY) -m audio_pouring.cli train --kind gru --steps $(BASELINE_STEPS) --out models/audio_gru.pt
	$(PY) -m audio_pouring.cli train --kind fc --steps $(TRAIN_STEPS) --out models/audio_fc.pt

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
