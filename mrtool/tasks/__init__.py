"""File-level jobs shared by the command line and the pipeline.

Each function reads its inputs with :mod:`mrtool.io`, calls one library function, writes its output
with :mod:`mrtool.io` and returns a small dict of what it did. ``mrtool.cli`` parses options and calls
one of these; ``mrtool.pipeline`` calls the same ones, so both produce byte-identical files.
"""
