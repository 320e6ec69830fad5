# mrtool: `make demo` sets everything up and runs the main job on the bundled fixtures;
# `make test` runs the test suite. Both create the project virtual environment on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
MRTOOL := $(BIN)/mrtool
OUT    := out

# Each capability adds its demo step here (and a demo-NAME target below).
DEMO_TARGETS := demo-info demo-synth demo-combine demo-derive demo-preview demo-view demo-ao demo-pipeline demo-farm

.PHONY: all demo test bench lint clean distclean venv corpus fit-derive $(DEMO_TARGETS)

all: test

# The install line below is part of what the environment depends on: a change to the extras it
# names must reinstall, so the stamp depends on this Makefile too. The editable install also
# compiles the native kernels (setup.py: mrtool/_native/*.c, a C99 compiler is a prerequisite), so
# a change to their sources reinstalls as well.
NATIVE_SRC := setup.py $(wildcard mrtool/_native/*.c mrtool/_native/*.h)
$(VENV)/.installed: pyproject.toml Makefile $(NATIVE_SRC)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,farm]'
	@# compile the bytecode now, as a non-editable install does: where PYTHONDONTWRITEBYTECODE is set every
	@# command would compile mrtool's modules again, 0.06-0.13 s of CPU (docs/benchmarks.md "Start-up")
	$(BIN)/python -m compileall -q mrtool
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

# The derive corpus (issue 12): about 1.8 GB of Debian game-data packages fetched with apt-get
# download into .corpus/ (git-ignored), sets written at 256 and 512 texels, tools/corpus_manifest.json
# rewritten. Never needed by `make test` or `make demo`. fit-derive refits derive's presets on it.
corpus: $(VENV)/.installed
	$(BIN)/python tools/corpus.py

fit-derive: $(VENV)/.installed
	$(BIN)/python tools/fit_derive.py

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

# derive (issue 6): photo -> depth + normal (+ a photo | depth | normal sheet to look at) for each
# fixture photo, with the preset (or key light) that suits it; normals -> integrate round trip;
# the green convention of an artist's normal map measured against its height map. brick.png has light
# mortar, so bright is deep there (--invert). The two skimage photos do not tile: derived once with
# --no-wrap (maps that do not tile either), and brick.png once more after make-tileable (maps that do).
DERIVE_OUT := $(OUT)/derive
demo-derive: $(VENV)/.installed | $(OUT)
	@mkdir -p $(DERIVE_OUT)
	$(MRTOOL) derive fixtures/redeclipse_wicked_wickedstone5/wickedstone5.jpg --preset stone --bits 16 \
	  --depth $(DERIVE_OUT)/wickedstone5_depth.png --normal $(DERIVE_OUT)/wickedstone5_normal.png \
	  --sheet $(DERIVE_OUT)/wickedstone5_sheet.png
	$(MRTOOL) derive fixtures/cube2_castell_wall_gk_v03/castell_wall_gk_v03_cc.jpg --preset bricks --bits 16 \
	  --depth $(DERIVE_OUT)/castell_wall_depth.png --normal $(DERIVE_OUT)/castell_wall_normal.png \
	  --sheet $(DERIVE_OUT)/castell_wall_sheet.png
	$(MRTOOL) derive fixtures/nexuiz_terraintex_rock02b/rock02b.png --light 90 --bits 16 \
	  --depth $(DERIVE_OUT)/rock02b_depth.png --normal $(DERIVE_OUT)/rock02b_normal.png \
	  --relief $(DERIVE_OUT)/rock02b_relief.png --sheet $(DERIVE_OUT)/rock02b_sheet.png
	$(MRTOOL) derive fixtures/skimage/brick.png --preset bricks --invert --no-wrap --bits 16 \
	  --depth $(DERIVE_OUT)/brick_depth.png --normal $(DERIVE_OUT)/brick_normal.png --sheet $(DERIVE_OUT)/brick_sheet.png
	$(MRTOOL) derive fixtures/skimage/gravel.png --no-wrap --bits 16 \
	  --depth $(DERIVE_OUT)/gravel_depth.png --normal $(DERIVE_OUT)/gravel_normal.png --sheet $(DERIVE_OUT)/gravel_sheet.png
	$(MRTOOL) make-tileable fixtures/skimage/brick.png fixtures/skimage/gravel.png --kind color \
	  -o '$(DERIVE_OUT)/{stem}_tiled.png'
	$(MRTOOL) derive $(DERIVE_OUT)/brick_tiled.png --preset bricks --invert --bits 16 \
	  --depth $(DERIVE_OUT)/brick_tiled_depth.png --normal $(DERIVE_OUT)/brick_tiled_normal.png \
	  --sheet $(DERIVE_OUT)/brick_tiled_sheet.png
	$(MRTOOL) synth weave -o $(DERIVE_OUT)/weave_depth.png --size 256 --bits 16
	$(MRTOOL) normals $(DERIVE_OUT)/weave_depth.png -o $(DERIVE_OUT)/weave_normal.png --depth-scale 0.05
	$(MRTOOL) integrate $(DERIVE_OUT)/weave_normal.png -o $(DERIVE_OUT)/weave_integrated.tif --bits float
	$(MRTOOL) integrate fixtures/redeclipse_wicked_wickedstone5/wickedstone5n.jpg --green directx --bits 16 \
	  -o $(DERIVE_OUT)/wickedstone5_integrated.png
	$(MRTOOL) info fixtures/redeclipse_wicked_wickedstone5/wickedstone5n.jpg \
	  --against fixtures/redeclipse_wicked_wickedstone5/wickedstone5z.jpg > $(DERIVE_OUT)/wickedstone5_against.txt
	@echo "wrote $(DERIVE_OUT)/ (look at the *_sheet.png files: photo | depth, black = deep | normal)"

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

# Issue 3: AO of every fixture that carries relief (height maps; the rock's A channel; the two grey
# photos read as height maps) and of three synthetic maps, each with a depth | AO picture; then Eq. 6.
# brick.png is a photo that does not tile: bake-ao says so (its AO wraps around the borders), as it
# would for any such map.
ADEMO := $(OUT)/ao
demo-ao: $(VENV)/.installed | $(OUT)
	@mkdir -p $(ADEMO)
	$(MRTOOL) bake-ao fixtures/redeclipse_wicked_wickedstone5/wickedstone5z.jpg --height --depth-scale 0.05 \
	    -o $(ADEMO)/wickedstone5_ao.png --side-by-side $(ADEMO)/wickedstone5_sheet.png
	$(MRTOOL) bake-ao fixtures/cube2_castell_wall_gk_v03/castell_wall_gk_v03_hm.jpg --height --depth-scale 0.05 \
	    -o $(ADEMO)/castell_wall_ao.png --side-by-side $(ADEMO)/castell_wall_sheet.png
	$(MRTOOL) bake-ao fixtures/nexuiz_terraintex_rock02b/rock02b_norm.png --channel A --height --depth-scale 0.06 \
	    --bits 16 -o $(ADEMO)/rock02b_ao.png --side-by-side $(ADEMO)/rock02b_sheet.png
	@for f in brick gravel; do \
	    $(MRTOOL) bake-ao fixtures/skimage/$$f.png --height --depth-scale 0.03 \
	        -o $(ADEMO)/$${f}_ao.png --side-by-side $(ADEMO)/$${f}_sheet.png || exit 1; done
	@for k in bricks pits noise; do \
	    $(MRTOOL) synth $$k -o $(ADEMO)/synth_$$k.png --size 256 && \
	    $(MRTOOL) bake-ao $(ADEMO)/synth_$$k.png --depth-scale 0.1 \
	        -o $(ADEMO)/synth_$${k}_ao.png --side-by-side $(ADEMO)/synth_$${k}_sheet.png || exit 1; done
	$(MRTOOL) rescale-ao $(ADEMO)/wickedstone5_ao.png --depth-scale 0.1 -o $(ADEMO)/wickedstone5_ao_x2.png
	$(MRTOOL) bake-ao $(CASTELL)_hm.jpg --height --depth-scale 0.05 -o $(ADEMO)/castell_wall_ao16.png --bits 16 \
	    --bent-normal $(ADEMO)/castell_wall_bent.png --horizons $(ADEMO)/castell_wall_horizon.png \
	    --curvature $(ADEMO)/castell_wall_curvature.png --side-by-side $(ADEMO)/castell_wall_extras_sheet.png
	$(MRTOOL) curvature $(ADEMO)/synth_bricks.png --depth-scale 0.1 -o $(ADEMO)/synth_bricks_curvature.png
	@echo "wrote $(ADEMO)/*_ao.png and the depth | AO pictures $(ADEMO)/*_sheet.png; depth | AO | bent normal | curvature in $(ADEMO)/castell_wall_extras_sheet.png"

# --- preview (issue 5) ---
# Renders what pack and combine make: demo-combine's rock relief (base.png) and its Shaped-Fabric-like
# meta-relief (shaped.png), the castle wall packed here with baked AO, and synthetic bricks
# (tools/preview_textures.py); on the plane, cube and teapot, with and without AO; a runtime layer
# stack with a fractional tile factor; a close-up; and three labelled sweeps.
PV      := $(OUT)/preview
PV_TEX  := $(PV)/textures
CASTELL := fixtures/cube2_castell_wall_gk_v03/castell_wall_gk_v03
PV_COL  := $(CASTELL)_cc.jpg
demo-preview: $(VENV)/.installed demo-combine | $(OUT)
	@mkdir -p $(PV_TEX)
	$(BIN)/python tools/preview_textures.py $(PV_TEX)
	$(MRTOOL) pack --normal $(CASTELL)_nm.jpg --green directx --depth $(CASTELL)_hm.jpg --height \
	  --depth-scale 0.06 --bake-ao --bits 16 -o $(PV_TEX)/castell_relief.png
	@for m in plane cube teapot; do \
	  echo "preview: bricks, castle wall, rock relief and meta-relief on $$m"; \
	  $(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/bricks_$$m.png --mesh $$m || exit 1; \
	  $(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/bricks_$$m-noao.png --mesh $$m --no-ao || exit 1; \
	  $(MRTOOL) preview $(PV_TEX)/castell_relief.png -o $(PV)/castell_$$m.png --mesh $$m --color $(PV_COL) || exit 1; \
	  $(MRTOOL) preview $(CDEMO)/base.png -o $(PV)/rock_$$m.png --mesh $$m || exit 1; \
	  $(MRTOOL) preview $(CDEMO)/shaped.png -o $(PV)/shaped_$$m.png --mesh $$m || exit 1; \
	  $(MRTOOL) preview $(CDEMO)/shaped.png -o $(PV)/shaped_$$m-noao.png --mesh $$m --no-ao || exit 1; \
	done
	$(MRTOOL) preview $(CDEMO)/base.png -o $(PV)/stack_teapot.png --mesh teapot \
	  --layer $(CDEMO)/detail.png:wn=0.3,wd=0.3,tile=5.5 --spp 4 --aov $(PV)/stack_teapot_aov.exr --stats
	$(MRTOOL) preview $(CDEMO)/shaped.png -o $(PV)/closeup_shaped_plane.png \
	  --eye 0.05,-0.42,0.2 --target 0,-0.12,0 --spp 4
	$(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/sweep_depth_scale.png --size 320x320 \
	  --sweep depth-scale=0.02,0.06,0.12
	$(MRTOOL) preview $(CDEMO)/shaped.png -o $(PV)/sweep_ao_teapot.png --size 384x384 --mesh teapot \
	  --sweep ao=on,off
	$(MRTOOL) preview $(PV_TEX)/bricks_relief.png -o $(PV)/sweep_search.png --size 320x320 --mesh cube \
	  --sweep search=exact,linear --steps 8 --refine 2
	$(MRTOOL) preview $(PV_TEX)/castell_relief.png -o $(PV)/sweep_light.png --size 256x256 \
	  --sweep light-azimuth=0,90,180,270

# --- view (issue 16) ---
# The paper's runtime in a browser: self-contained WebGL2 pages (open them from disk, no server)
# of demo-combine's rock base with the stone detail as a live layer stack on the teapot (the
# paper's Shaped Fabric weights, tile 5.5), its baked meta-relief on the cube, the castle wall with
# its colour on the teapot; and the shader pair for engines.
VIEW := $(OUT)/view
demo-view: $(VENV)/.installed demo-combine | $(OUT)
	@mkdir -p $(VIEW)/textures
	$(BIN)/python tools/preview_textures.py $(VIEW)/textures
	$(MRTOOL) pack --normal $(CASTELL)_nm.jpg --green directx --depth $(CASTELL)_hm.jpg --height \
	  --depth-scale 0.06 --bake-ao --bits 16 -o $(VIEW)/textures/castell_relief.png
	$(MRTOOL) view $(CDEMO)/base.png --layer $(CDEMO)/detail.png:wn=0.3,wd=0.3,tile=5.5 --mesh teapot \
	  -o $(VIEW)/stack_teapot.html
	$(MRTOOL) view $(CDEMO)/shaped.png --mesh cube -o $(VIEW)/shaped_cube.html
	$(MRTOOL) view $(VIEW)/textures/castell_relief.png --color $(PV_COL) --mesh teapot -o $(VIEW)/castell_teapot.html
	$(MRTOOL) view $(VIEW)/textures/bricks_relief.png --mesh plane -o $(VIEW)/bricks_plane.html
	$(MRTOOL) shader -o $(VIEW)/shaders
	@echo "open $(VIEW)/*.html in a browser with WebGL2: drag to orbit, wheel to zoom, sliders on the left"

# The example scene (examples/scene.toml) built through examples/Makefile with make -j2: mrtool build
# per target with depfiles, plus one material made by hand with the individual commands, compared.
demo-pipeline: $(VENV)/.installed
	$(MAKE) -C examples -j2 --no-print-directory MRTOOL=$(abspath $(MRTOOL))
	@echo "pipeline demo outputs are in examples/out/ (the recipe's) and examples/hand/ (by hand)"

# demo-farm (issue 8): a real Dask scheduler and 2 workers on 127.0.0.1 only (docs/farm.md), an AO
# bake split by azimuth and compared byte for byte with the local bake, then the example scene built
# on the cluster twice (the second finds everything in the cache). The cluster stops at the end.
FARM := $(OUT)/farm
demo-farm: $(VENV)/.installed | $(OUT)
	@mkdir -p $(FARM) && rm -f $(FARM)/scheduler.json
	@set -e; \
	$(BIN)/dask scheduler --host 127.0.0.1 --port 0 --no-dashboard --dashboard-address 127.0.0.1:0 \
	    --scheduler-file $(FARM)/scheduler.json > $(FARM)/dask.log 2>&1 & sched=$$!; \
	MRTOOL_THREADS=1 $(BIN)/dask worker --scheduler-file $(FARM)/scheduler.json --host 127.0.0.1 \
	    --nworkers 2 --nthreads 1 --no-dashboard >> $(FARM)/dask.log 2>&1 & work=$$!; \
	trap 'kill $$work $$sched 2>/dev/null; wait 2>/dev/null' EXIT; \
	export MRTOOL_SCHEDULER=$(FARM)/scheduler.json MRTOOL_WORKERS_TIMEOUT=120; \
	$(MRTOOL) synth noise -o $(FARM)/depth.png --size 512; \
	$(MRTOOL) bake-ao $(FARM)/depth.png -o $(FARM)/ao_local.png --depth-scale 0.05 --scheduler none; \
	$(MRTOOL) bake-ao $(FARM)/depth.png -o $(FARM)/ao_farm.png --depth-scale 0.05; \
	cmp $(FARM)/ao_local.png $(FARM)/ao_farm.png && echo "ao_farm.png == ao_local.png (byte for byte)"; \
	$(MRTOOL) build examples/scene.toml; \
	$(MRTOOL) build examples/scene.toml
	@echo "farm demo outputs are in $(FARM)/ and examples/out/ (dask's log: $(FARM)/dask.log)"

clean:
	rm -rf $(OUT) .pytest_cache .hypothesis
	$(MAKE) -C examples --no-print-directory clean

distclean: clean
	rm -rf $(VENV) *.egg-info
