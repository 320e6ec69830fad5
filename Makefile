# mrtool: `make demo` sets everything up and runs the main job on the bundled fixtures;
# `make test` runs the test suite. Both create the project virtual environment on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
MRTOOL := $(BIN)/mrtool
OUT    := out

# Each capability adds its demo step here (and a demo-NAME target below).
DEMO_TARGETS := demo-info demo-synth

.PHONY: all demo test bench lint clean distclean venv $(DEMO_TARGETS)

all: test

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,farm]'
	@touch $@

$(VENV)/.bench-installed: $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -e '.[dev,farm,bench]'
	@touch $@

venv: $(VENV)/.installed

test: $(VENV)/.installed
	$(BIN)/python -m pytest

lint: $(VENV)/.installed
	$(BIN)/ruff check mrtool tests tools

bench: $(VENV)/.bench-installed
	$(MRTOOL) bench --write

demo: $(DEMO_TARGETS)
	@echo
	@echo "demo outputs are in $(OUT)/:"
	@find $(OUT) -type f | sort | sed 's/^/  /'

$(OUT):
	@mkdir -p $(OUT)

demo-info: $(VENV)/.installed | $(OUT)
	$(MRTOOL) info fixtures/*/* > $(OUT)/info.txt
	@echo "wrote $(OUT)/info.txt (mrtool info over every fixture)"

SYNTH_KINDS := flat sine bricks pits grooves weave noise
demo-synth: $(VENV)/.installed | $(OUT)
	@mkdir -p $(OUT)/synth
	@for k in $(SYNTH_KINDS); do $(MRTOOL) synth $$k -o $(OUT)/synth/$$k.png --size 256 || exit 1; done

clean:
	rm -rf $(OUT) .pytest_cache .hypothesis

distclean: clean
	rm -rf $(VENV) *.egg-info
