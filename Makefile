# `make demo` and `make test` set themselves up; `make setup` is idempotent and fast when nothing changed.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
EXTRAS := rosbag,evo,test,baselines,orbslam,video

.PHONY: setup demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	# torch first and pinned: pip takes the CPU build on this disk instead of a multi-GB CUDA build
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[$(EXTRAS)]"
	touch $(STAMP)

demo: setup
	$(BIN)/marvo demo --out demo_out

test: setup
	$(BIN)/ruff check src tests
	$(BIN)/python -m pytest -n 2 tests

clean:
	rm -rf $(VENV) demo_out
