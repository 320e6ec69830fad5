"""mrtool: asset-baking toolchain for relief and meta-relief textures.

Importing this package is cheap on purpose: nothing heavy (numpy, OpenImageIO, the native
kernels) is imported here, so ``mrtool --help`` stays instant.
"""

__version__ = "0.1.0"
