# An asset pipeline that uses mrtool from make (docs/recipes.md, "Using mrtool from your own
# Makefile"). Run it here with an installed mrtool, or from the repository with `make demo-pipeline`.
#
#   make            # the whole scene, two ways, and a check that both ways agree
#   make -j2        # the same in parallel: the rules share one cache safely
#   make clean
#
# Part 1 asks mrtool to build each target of scene.toml and includes the depfiles it writes, so
# editing a texture or the recipe reruns exactly the rules that read it. Part 2 builds one material
# (castle_wall) with plain rules calling the individual commands; `check` compares the two.

MRTOOL ?= mrtool
RECIPE := scene.toml
FIX    := ../fixtures

.PHONY: all recipe hand check clean
all: check

# --- part 1: one `mrtool build` rule per target, with depfiles --------------------------------

OUTPUTS := out/castle_wall.png out/mossy_rock.png out/stone_floor.png out/brick_flat.tif \
           out/castle_teapot.png out/floor_plane.png

recipe: $(OUTPUTS)

# One rule per output (not a pattern with several targets, which make would run once for all).
# The target's name is the file's stem; its depfile goes beside it.
$(OUTPUTS): $(RECIPE)
	$(MRTOOL) build $(RECIPE) $(basename $(notdir $@)) -q --depfile out/$(basename $(notdir $@)).d

-include $(wildcard out/*.d)

# --- part 2: the castle_wall material by hand, one command per step ---------------------------
# Same parameters as [materials.castle_wall] in scene.toml. The intermediate file names match the
# recipe's (relief.exr, ao.exr, ...: the tasks record input file names in the metadata), so the
# result is byte-identical to out/castle_wall.png.

HM := $(FIX)/cube2_castell_wall_gk_v03/castell_wall_gk_v03_hm.jpg
NM := $(FIX)/cube2_castell_wall_gk_v03/castell_wall_gk_v03_nm.jpg
GRAVEL := $(FIX)/skimage/gravel.png
DS := 0.05

hand: hand/castle_wall.png

hand/castle/ao.exr: $(HM)
	@mkdir -p $(@D)
	$(MRTOOL) bake-ao $< -o $@ --depth-scale $(DS) --height --bits float

hand/castle/relief.exr: $(NM) $(HM) hand/castle/ao.exr
	$(MRTOOL) pack --normal $(NM) --green directx --depth $(HM) --height \
	    --ao hand/castle/ao.exr --depth-scale $(DS) -o $@ --bits float

# the depth alone: the normals are the depth's own, which pack computes without --normal
hand/gravel/depth.exr: $(GRAVEL)
	@mkdir -p $(@D)
	$(MRTOOL) derive $< --depth $@ --preset stone --bits float

hand/gravel/ao.exr: hand/gravel/depth.exr
	$(MRTOOL) bake-ao $< -o $@ --depth-scale $(DS) --bits float

hand/gravel/relief.exr: hand/gravel/depth.exr hand/gravel/ao.exr
	$(MRTOOL) pack --depth hand/gravel/depth.exr --ao hand/gravel/ao.exr --depth-scale $(DS) \
	    -o $@ --bits float

hand/castle_wall.png: hand/castle/relief.exr hand/gravel/relief.exr
	$(MRTOOL) combine hand/castle/relief.exr hand/gravel/relief.exr:wn=0.3,wd=0.3,tile=4 \
	    -o $@ --bits 16

# --- both ways agree ---------------------------------------------------------------------------

check: recipe hand
	cmp hand/castle_wall.png out/castle_wall.png
	@echo "hand-made and recipe-built castle_wall.png are byte-identical"
	@echo "outputs:"; for f in $(OUTPUTS); do echo "  $(CURDIR)/$$f"; done

clean:
	rm -rf out hand .mrtool-cache
