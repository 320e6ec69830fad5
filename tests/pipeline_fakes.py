"""Test-only product kinds for the pipeline tests.

They stand in for the real steps (same kind names, same inputs and outputs) so that the engine's
behaviour (what is built, when, in which order, what is reused) is checked in milliseconds and
independently of the image code. Each writes a small JSON "image" that records its step, its
parameters and the hashes of the inputs it read, so a change anywhere upstream changes the bytes
downstream, exactly like real images. Every call is appended to the log file named by
$MRTOOL_FAKE_LOG (O_APPEND: safe from several worker processes); $MRTOOL_FAKE_SLEEP makes each
step take that long (for the SIGTERM test).
"""

import hashlib
import json
import os
import time

from mrtool.errors import InputError
from mrtool.pipeline import kinds

STEPS = ("synth", "bake_ao", "derive", "pack", "combine", "preview", "make_tileable", "bake_extras")


def _fake(step):
    def run(inputs, outputs, params):
        log = os.environ.get("MRTOOL_FAKE_LOG")
        delay = float(os.environ.get("MRTOOL_FAKE_SLEEP", "0"))
        read = {}
        for role, path in sorted(inputs.items()):
            try:
                with open(path, "rb") as f:
                    read[role] = hashlib.sha256(f.read()).hexdigest()[:16]
            except OSError:
                raise InputError(f"{path}: cannot read it") from None
            if os.environ.get("MRTOOL_FAKE_FAIL") == os.path.basename(path):
                raise InputError(f"{path}: fake failure")
        if delay:
            time.sleep(delay)
        for name, path in outputs.items():
            shown = params
            if step == "bake_ao" and name == "ao":   # as the real sweep: its AO is the plain bake's bytes,
                shown = {k: v for k, v in params.items() if k not in ("green", "extra_bits")}  # extras or not
            body = json.dumps({"step": step, "out": name, "params": shown, "read": read},
                              sort_keys=True)
            with open(path, "w") as f:
                f.write(body + "\n")
        if log:
            fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                from mrtool import threads

                os.write(fd, (json.dumps({"step": step, "outputs": sorted(outputs),
                                          "threads": threads.current(), "pid": os.getpid(),
                                          "params": params, "inputs": dict(sorted(inputs.items()))})
                              + "\n").encode())
            finally:
                os.close(fd)
        return {"step": step}
    return run


def install():
    """Replace the real steps by the fakes; returns the originals for `restore`."""
    saved = {name: kinds.registered()[name] for name in STEPS}
    for name in STEPS:
        kinds.register(name, _fake(name), replace=True)
    return saved


def restore(saved):
    for name, kind in saved.items():
        kinds.register(name, kind.run, version=kind.version, replace=True)


def read_log(path):
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]
