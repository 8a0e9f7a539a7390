# One-command set-up: every target first creates/updates .venv (idempotent, fast when current).
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo test bench clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(VPY) -m tgn_ros.cli demo-scene

test: $(STAMP)
	$(VPY) -m pytest -q test

bench: $(STAMP)
	$(VPY) -m tgn_ros.cli bench-graph

clean:
	rm -rf $(VENV) build install log
