# Two front doors: `make demo` (the simulated pour) and `make test`.
# Two packages: audio_pouring/ (Python: the nodes, the core, their tests, bench/, tools/)
# and audio_pouring_interfaces/ (its action and messages), built here from the PyPI wheels.
VENV ?= .venv
PY := $(abspath $(VENV))/bin/python
PKG := audio_pouring
IFACES := audio_pouring_interfaces
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: setup test bench demo train clean

PKG_FILES := $(addprefix $(PKG)/,setup.py setup.cfg package.xml) \
  $(shell find $(PKG)/audio_pouring $(PKG)/config $(PKG)/models $(PKG)/launch -type f -not -name '*.pyc' 2>/dev/null)
# audio_common's messages, for the tests of spectrogram_node's audio_common input
# (a ROS install has them: ros-jazzy-audio-common-msgs)
AUDIO_COMMON := $(PKG)/test/audio_common_msgs
IFACE_FILES := $(shell find $(IFACES) $(AUDIO_COMMON) -type f 2>/dev/null) scripts/build_interfaces.sh

# Debian packages: PortAudio for sounddevice, PulseAudio for the virtual
# microphone that mic_node's tests and benchmark capture from. The simulated
# pour (make demo) needs neither.
SYSTEM_PACKAGES := libportaudio2 pulseaudio pulseaudio-utils libasound2-plugins

# The Debian packages $(1) that are missing: installed as root, else named, and make stops
define debian_packages
	@missing=$$(for p in $(1); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else echo "missing Debian packages: sudo apt-get install $$missing" >&2; exit 1; fi; \
	fi
	mkdir -p $(VENV) && touch $@
endef

$(VENV)/.system: Makefile
	$(call debian_packages,$(SYSTEM_PACKAGES))

$(VENV)/.deps: requirements.txt requirements-core.txt requirements-interfaces.txt
	python3 -m venv $(VENV)
	# colcon, crawling a workspace with this repository in it, must not take the wheels'
	# share/*/package.xml in the venv for source packages
	touch $(VENV)/COLCON_IGNORE
	$(PY) -m pip install --quiet --upgrade 'pip<26' 'setuptools<80' wheel
	$(PY) -m pip install --quiet -r requirements.txt
	touch $@

# cmake and a C++ compiler build the interfaces (rosidl generates C and Python from them)
BUILD_TOOLS := cmake g++ make
$(VENV)/.buildtools: Makefile
	$(call debian_packages,$(BUILD_TOOLS))

$(VENV)/.interfaces: $(VENV)/.deps $(VENV)/.buildtools $(IFACE_FILES)
	scripts/build_interfaces.sh $(VENV) build/interfaces $(IFACES) $(AUDIO_COMMON)
	touch $@

# A real (not editable) install: it puts share/ and the lib/audio_pouring
# launchers that `ros2 run` needs in the venv. Tests import the source tree.
$(VENV)/.installed: $(VENV)/.interfaces $(PKG_FILES)
	cd $(PKG) && $(PY) -m pip install --quiet --no-deps --no-build-isolation --force-reinstall .
	touch $@

setup: $(VENV)/.installed

# The tests, the benchmarks and training run in the package's folder: they import its source tree
test: setup $(VENV)/.system
	cd $(PKG) && $(PY) -m pytest -q test

bench: setup $(VENV)/.system
	cd $(PKG) && $(PY) -m bench.run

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
	cd $(PKG) && for m in $(LSTM_MEMBERS); do s=$${m%%:*}; \
	  $(PY) -m audio_pouring.cli train --kind lstm --steps $(TRAIN_STEPS) --seed $$s \
	    --out build/members/pouringnet_lstm_seed$$s.pt || exit 1; \
	  $(PY) -m audio_pouring.cli train --init build/members/pouringnet_lstm_seed$$s.pt \
	    --steps $(CYCLE2_STEPS) --lr $(CYCLE2_LR) --seed 1$$s --tilting $${m##*:} \
	    --out build/members/pouringnet_lstm_seed$${s}_cycle2.pt || exit 1; \
	  $(PY) -m audio_pouring.cli train --init build/members/pouringnet_lstm_seed$${s}_cycle2.pt \
	    --steps $(CYCLE3_STEPS) --lr $(CYCLE3_LR) --seed 2$$s --tilting $${m##*:} \
	    --dribble $(DRIBBLE) --out build/members/pouringnet_lstm_seed$${s}_cycle3.pt || exit 1; \
	done
	cd $(PKG) && $(PY) -m audio_pouring.cli ensemble $(MEMBERS) --out models/pouringnet_lstm.pt
	cd $(PKG) && $(PY) -m audio_pouring.cli train --kind gru --steps $(BASELINE_STEPS) --out models/audio_gru.pt
	cd $(PKG) && $(PY) -m audio_pouring.cli train --kind fc --steps $(TRAIN_STEPS) --out models/audio_fc.pt

clean:
	rm -rf $(VENV) build $(PKG)/build $(PKG)/*.egg-info $(PKG)/.pytest_cache
