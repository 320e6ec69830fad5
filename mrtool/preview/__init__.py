#: Supersampling factors accepted by preview --spp and a recipe's spp (a k x k grid of samples per
#: pixel, box filtered). Here, not in render, so that a recipe is validated without numpy.
SPP_VALUES = (1, 4, 9, 16, 25, 36, 49, 64)
#: The vertical fields of view the camera accepts, in degrees (narrower is a telescope, wider
#: than 170 distorts beyond use and 180 is no perspective at all).
FOV_RANGE = (0.5, 170.0)
#: Memory one sample holds while it is rendered (--size x --spp samples): the triangle index
#: (int32) and the rasteriser's depth (float64), linear RGB (3 float32) and the AOVs (4 float32).
BYTES_PER_SAMPLE = 4 + 8 + 12 + 16


def physical_memory() -> int | None:
    """This machine's memory in bytes, or None where the system does not say."""
    import os

    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def render_size_words(width: int, height: int, spp: int, size: str = "--size", spp_name: str = "--spp") -> str:
    samples = width * height * spp
    return (f"{size} {width}x{height} at {spp_name} {spp} ({samples / 1e9:.3g} G samples, about "
            f"{samples * BYTES_PER_SAMPLE / 2**30:.0f} GiB)")


def render_memory_problem(width: int, height: int, spp: int, size: str = "--size", spp_name: str = "--spp"):
    """Why a render of ``width`` x ``height`` pixels at ``spp`` samples each cannot fit in this
    machine's memory (its sample buffers alone exceed it), or None. Found before any work: later it
    could only fail with an out-of-memory error that names no option, or be killed."""
    have = physical_memory()
    if have is not None and width * height * spp * BYTES_PER_SAMPLE > have:
        return (f"{render_size_words(width, height, spp, size, spp_name)}: more than this machine's "
                f"{have / 2**30:.0f} GiB of memory; lower {size} or {spp_name}")
    return None
