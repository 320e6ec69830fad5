"""mrtool's ahead-of-time compiled kernels (C99, built by setup.py; issue 14).

One extension module per kernel family, ``mrtool/_native/<name>.c`` -> ``mrtool._native.<name>``.
They are never the API: each kernel sits behind one Python function in the module that owns the
concept (mrtool.ao, mrtool.preview.relief, ...), which validates dtypes, shapes and contiguity and
passes the thread count from :mod:`mrtool.threads`. Arrays cross by the buffer protocol
(``common.h``); the kernels release the GIL while they run.
"""
