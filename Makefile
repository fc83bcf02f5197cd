# Each target builds its own virtual environment; nothing is needed beyond python3 and make.
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench docs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,plot]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m stabflow.demo --out demo-out

test: $(STAMP)
	$(PY) -m pytest

# The benchmark compares against ffmpeg's vid.stab: Debian's ffmpeg carries it.
bench: $(STAMP)
	@command -v ffmpeg >/dev/null 2>&1 && ffmpeg -hide_banner -filters 2>/dev/null | grep -q vidstabdetect \
	  || (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg >/dev/null)
	$(PY) bench/run.py --repeat 3
	$(PY) bench/live.py
	$(PY) bench/speed.py --out docs/speed.md

docs: $(STAMP)
	$(VENV)/bin/stabflow inspect --markdown > docs/reference.md

clean:
	rm -rf $(VENV) demo-out bench-out
