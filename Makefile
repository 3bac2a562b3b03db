# fruitapp: `make app` serves the dashboard, `make test` runs every test. Both install what they need
# into .venv first (once: the stamp file makes the second run fast).
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fruitapp-installed
PORT ?= 8866
# This machine's pip configuration points at local wheel folders that may not exist; hide those warnings.
QUIET_PIP := { grep -v "is ignored: it is neither a file nor a directory" || true; }
PIP := $(PY) -m pip --disable-pip-version-check --quiet

.PHONY: install bench-install app test test-fast bench train-model train-apples-model train-accurate-model demo-data chromium clean help walkthrough

help:
	@echo "make app     install (first time) and serve the dashboard on http://127.0.0.1:$(PORT)/"
	@echo "make test    install (first time) and run every test: unit, notebook (nbval), browser"
	@echo "make bench   render the benchmark orchards, run every benchmark, rewrite docs/BENCHMARKS.md (hours)"

install: $(STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch==2.13.0 first: it is the CPU build on this machine's disk; any other spec pulls a CUDA build.
$(STAMP): pyproject.toml | $(PY)
	$(PIP) install torch==2.13.0 2>&1 | $(QUIET_PIP)
	$(PIP) install -e '.[app,dev,bytetrack]' 2>&1 | $(QUIET_PIP)
	$(PIP) install --no-deps 'trackeval==1.3.0' 'trackers==2.6.1' 'supervision==0.31.3' 2>&1 | $(QUIET_PIP)
	$(PY) -c "import fruitapp, torch, cv2, pycolmap, filterpy, voila, plotly, viser, motmetrics, trackeval, trackers, supervision"
	touch $@

# What the benchmarks add (the trackers they compare are in the main install).
BENCH_STAMP := $(VENV)/.fruitapp-bench-installed
bench-install: $(BENCH_STAMP)
$(BENCH_STAMP): $(STAMP)
	$(PIP) install -e '.[bench]' 2>&1 | $(QUIET_PIP)
	$(PY) -c "import av"
	touch $@

# Browser tests drive Debian's chromium (never a downloaded browser).
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing Debian's chromium for the browser tests"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends chromium >/dev/null; }

app: install
	$(VENV)/bin/fruitapp app --port $(PORT)

test: install chromium
	$(PY) -m ruff check fruitapp tests bench
	$(PY) -m pytest --nbval-lax -p no:cacheprovider --durations=25
	$(PY) -m pytest --nbval -p no:cacheprovider notebooks/walkthrough.ipynb

# Re-runs the walkthrough notebook and stores its outputs (after a deliberate change of a count);
# review the diff before committing it.
walkthrough: install
	$(PY) -m jupyter nbconvert --to notebook --execute --inplace notebooks/walkthrough.ipynb

# Unit tests only (no notebook, no browser): the quick loop while developing.
test-fast: install
	$(PY) -m pytest -p no:cacheprovider -m "not browser and not slow" tests

# Every benchmark (python -m bench list), each writing docs/benchmarks/KEY.md, then docs/BENCHMARKS.md
# from them. The segmentation and fine-tuning ones read ../shared/data (the real tiles).
bench: bench-install
	$(PY) -m bench all

# Re-renders the bundled demo orchard (data_samples/demo, about 20 MB, committed); same seed, same bytes.
DEMO_ARGS := --trees 3 --frames 40 --size 800x600 --seed 0 --calipers 20 --set jpeg_quality=85 -q
demo-data: install
	rm -rf data_samples/demo
	$(VENV)/bin/fruitapp synth --preset day $(DEMO_ARGS) --out data_samples/demo/day
	$(VENV)/bin/fruitapp synth --preset night $(DEMO_ARGS) --out data_samples/demo/night
	$(VENV)/bin/fruitapp synth --preset day --row --trees 3 --frames 24 --size 800x600 --seed 0 --calipers 20 \
	  --set jpeg_quality=85 -q --out data_samples/demo/row
	du -sh data_samples/demo

# Retrain the shipped fast models from scratch: red apples only (the default, about 20 minutes on 2
# cores) and red + green apples (`apples`, about 45 minutes); review their cards before committing.
# An interrupted run goes on with: $(PY) -m bench train_apple_model ... --resume
train-model: install
	$(PY) -m bench train_apple_model --sets red --epochs 80 --out fruitapp/segment/weights/apple_fcn8s.pt
train-apples-model: install
	$(PY) -m bench train_apple_model --sets red green --epochs 100 --patience 10 \
	  --out fruitapp/segment/weights/apples_fcn8s.pt
train-accurate-model: install
	$(PY) -m bench train_apple_model --sets red green --encoder efficientnet-lite0 --learning-rate 0.002 \
	  --steps-per-epoch 50 --epochs 30 --patience 8 --half --out fruitapp/segment/weights/apple_lite0.pt

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
