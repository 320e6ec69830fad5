"""mrtool's ahead-of-time compiled kernels (C99, built by setup.py; issue 14).

One extension module per kernel family, ``mrtool/_native/<name>.c`` -> ``mrtool._native.<name>``.
They are never the API: each kernel sits behind one Python function in the module that owns the
concept (mrtool.ao, mrtool.preview.relief, ...), which validates dtypes, shapes and contiguity and
passes the thread count from :mod:`mrtool.threads`. Arrays cross by the buffer protocol
(``common.h``); the kernels release the GIL while they run.
"""

import os as _os

# libgomp (the OpenMP runtime of GCC builds) keeps its idle threads spinning for a while after each
# parallel region (OMP_WAIT_POLICY unset: GOMP_SPINCOUNT = 300000 spins). An AO bake runs a
# parallel region per batch and per polygon triangle with Python in between, so the spinning
# thread burned 10-15 % of the bake's CPU on this 2-core machine and slowed it under load (measured:
# 1024^2 at D = 50, 2.0 s CPU spinning, 1.7 s passive). PASSIVE makes idle threads sleep at once.
# The runtime reads it when it loads, i.e. with the first kernel module; a user's setting wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
