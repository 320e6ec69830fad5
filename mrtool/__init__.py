"""mrtool: asset-baking toolchain for relief and meta-relief textures.

Importing this package is cheap on purpose: nothing heavy (numpy, numba,
OpenImageIO) is imported here, so ``mrtool --help`` stays instant.
"""

__version__ = "0.1.0"

from .threads import prepare_numba_cache as _prepare_numba_cache

# Before anything can import numba: an installed (read-only) package folder must not be its cache.
_prepare_numba_cache()
