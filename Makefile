# mrtool: `make demo` sets everything up and runs the main job on the bundled fixtures;
# `make test` runs the test suite. Both create the project virtual environment on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
MRTOOL := $(BIN)/mrtool
OUT    := out

# Each capability adds its demo step here (and a demo-NAME target below).
DEMO_TARGETS := demo-info demo-synth demo-preview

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

# --- preview (issue 5) ---
# Packed relief / meta-relief textures from the fixtures (tools/preview_textures.py until `mrtool pack`
# and `mrtool combine` are on main), rendered on the plane, cube and teapot, with and without AO, a
# runtime layer stack with a fractional tile factor, and two labelled sweeps.
PV      := $(OUT)/preview
PV_TEX  := $(PV)/textures
PV_COL  := fixtures/cube2_castell_wall_gk_v03/castell_wall_gk_v03_cc.jpg
demo-preview: $(VENV)/.installed | $(OUT)
	@mkdir -p $(PV_TEX)
	$(BIN)/python tools/preview_textures.py $(PV_TEX)
	@for m in plane cube teapot; do \
	  echo "preview bricks / castell relief / castell meta-relief on $$m"; \
	  $(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/bricks_$$m.png --mesh $$m || exit 1; \
	  $(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/bricks_$$m-noao.png --mesh $$m --no-ao || exit 1; \
	  $(MRTOOL) preview $(PV_TEX)/castell_relief.png -o $(PV)/castell_$$m.png --mesh $$m --color $(PV_COL) || exit 1; \
	  $(MRTOOL) preview $(PV_TEX)/castell_meta.png -o $(PV)/meta_$$m.png --mesh $$m --color $(PV_COL) || exit 1; \
	done
	$(MRTOOL) preview $(PV_TEX)/castell_meta.png -o $(PV)/meta_teapot-noao.png --mesh teapot --color $(PV_COL) --no-ao
	$(MRTOOL) preview $(PV_TEX)/castell_relief.png -o $(PV)/stack_teapot.png --mesh teapot --color $(PV_COL) \
	  --layer $(PV_TEX)/stone_relief.png:wn=0.3,wd=0.3,tile=5.5 --spp 4 --aov $(PV)/stack_teapot_aov.exr --stats
	$(MRTOOL) preview $(PV_TEX)/castell_meta.png -o $(PV)/closeup_meta_plane.png --color $(PV_COL) \
	  --eye 0.05,-0.42,0.2 --target 0,-0.12,0 --spp 4
	$(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/sweep_depth_scale.png --size 320x320 \
	  --sweep depth-scale=0.02,0.06,0.12
	$(MRTOOL) preview $(PV_TEX)/castell_meta.png -o $(PV)/sweep_ao_teapot.png --size 384x384 --mesh teapot \
	  --sweep ao=on,off
	$(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/sweep_search.png --size 320x320 --mesh cube \
	  --sweep search=exact,linear --steps 8 --refine 2

clean:
	rm -rf $(OUT) .pytest_cache .hypothesis

distclean: clean
	rm -rf $(VENV) *.egg-info
