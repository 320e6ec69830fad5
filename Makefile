# mrtool: `make demo` sets everything up and runs the main job on the bundled fixtures;
# `make test` runs the test suite. Both create the project virtual environment on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
MRTOOL := $(BIN)/mrtool
OUT    := out

# Each capability adds its demo step here (and a demo-NAME target below).
DEMO_TARGETS := demo-info demo-synth demo-combine demo-pipeline

.PHONY: all demo test bench lint clean distclean venv $(DEMO_TARGETS)

all: test

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

$(VENV)/.bench-installed: $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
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

# Issue 4: a Base + fine-detail meta-relief texture like the paper's Shaped Fabric (weights 1.0 and 0.3):
# the nexuiz rock as the base, the wicked stone tiled 4 times as the detail, 16-bit (8 bits band depth).
CDEMO := $(OUT)/combine
ROCK  := fixtures/nexuiz_terraintex_rock02b/rock02b_norm.png
STONE := fixtures/redeclipse_wicked_wickedstone5
demo-combine: $(VENV)/.installed | $(OUT)
	@mkdir -p $(CDEMO)
	$(MRTOOL) pack --normal $(ROCK) --depth $(ROCK) --height --depth-scale 0.06 --bake-ao --bits 16 -o $(CDEMO)/base.png
	$(MRTOOL) pack --normal $(STONE)/wickedstone5n.jpg --green directx --depth $(STONE)/wickedstone5z.jpg \
	    --height --depth-scale 0.04 --bake-ao --bits 16 -o $(CDEMO)/detail.png
	$(MRTOOL) combine $(CDEMO)/base.png $(CDEMO)/detail.png:wn=0.3,wd=0.3,tile=4 --size 1024x1024 \
	    --bits 16 -o $(CDEMO)/shaped.png --contact-sheet $(CDEMO)/shaped_sheet.png
	$(MRTOOL) combine $(CDEMO)/base.png $(CDEMO)/detail.png:wn=0.3,wd=0.3,tile=4 --size 1024x1024 \
	    --normals derivative --ao rebake --bits 16 -o $(CDEMO)/shaped_rebake.png \
	    --contact-sheet $(CDEMO)/shaped_rebake_sheet.png
	$(MRTOOL) unpack $(CDEMO)/shaped.png --normal $(CDEMO)/shaped_normal_directx.png --green directx \
	    --depth $(CDEMO)/shaped_height.png --height --ao $(CDEMO)/shaped_ao.png
	$(MRTOOL) info $(CDEMO)/shaped.png > $(CDEMO)/shaped_info.txt
	@echo "wrote $(CDEMO)/shaped.png and its contact sheet $(CDEMO)/shaped_sheet.png (normal | AO | height | shaded)"

# The example scene (examples/scene.toml) built through examples/Makefile with make -j2: mrtool build
# per target with depfiles, plus one material made by hand with the individual commands, compared.
demo-pipeline: $(VENV)/.installed
	$(MAKE) -C examples -j2 --no-print-directory MRTOOL=$(abspath $(MRTOOL))
	@echo "pipeline demo outputs are in examples/out/ (the recipe's) and examples/hand/ (by hand)"

clean:
	rm -rf $(OUT) .pytest_cache .hypothesis
	$(MAKE) -C examples --no-print-directory clean

distclean: clean
	rm -rf $(VENV) *.egg-info
