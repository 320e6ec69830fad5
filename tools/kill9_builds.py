"""kill -9 a real `mrtool build` (and its workers) at random moments, rerun, compare with a clean
build (docs/reliability.md, "kill -9"). Usage: .venv/bin/python tools/kill9_builds.py [TRIALS]
Works in a temporary folder; prints one line per trial and the count of clean reruns."""
import hashlib
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

M = os.path.join(os.path.dirname(sys.executable), "mrtool")
BASE = tempfile.mkdtemp(prefix="mrtool-kill9-")
RECIPE = """
[sources.a]
synth = "pits"
size = 64
[sources.b]
synth = "noise"
size = 64
""" + "".join(f"""
[materials.m{i}]
depth_scale = 0.0{i + 2}
layers = [ {{ source = "a" }}, {{ source = "b", wn = 0.3, wd = 0.3, tile = 2 }} ]
""" for i in range(4))
def proj(name):
    p = os.path.join(BASE, name)
    shutil.rmtree(p, ignore_errors=True)
    os.makedirs(p)
    open(f"{p}/scene.toml", "w").write(RECIPE)
    return p
def outs(p):
    return {n: hashlib.sha256(open(f"{p}/out/{n}", "rb").read()).hexdigest()
            for n in sorted(os.listdir(f"{p}/out")) if not n.startswith(".")}
clean = proj("clean")
t0 = time.time()
subprocess.run([M, "build", "scene.toml", "-q"], cwd=clean, check=True)
full = time.time() - t0
want = outs(clean)
print(f"clean build {full:.2f} s, {len(want)} outputs")
random.seed(1)
results = []
for trial in range(int(sys.argv[1]) if len(sys.argv) > 1 else 8):
    p = proj(f"k{trial}")
    jobs = "2" if trial % 2 else "1"
    delay = random.uniform(0.05, full)
    proc = subprocess.Popen([M, "build", "scene.toml", "-q", "-j", jobs], cwd=p,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)     # the build and its workers, no clean-up at all
    proc.wait()
    left_before = [n for n in os.listdir(f"{p}/out")] if os.path.isdir(f"{p}/out") else []
    r = subprocess.run([M, "build", "scene.toml", "-q"], cwd=p, capture_output=True, text=True)
    got = outs(p)
    temps = [n for n in os.listdir(f"{p}/out") if n.startswith(".")]
    tmp_left = os.listdir(f"{p}/.mrtool-cache/tmp")
    ok = r.returncode == 0 and got == want and not temps and not tmp_left
    results.append(ok)
    print(f"trial {trial}: -j {jobs}, kill -9 at {delay:.2f} s, {len(left_before)} files in out/ "
          f"then; rerun rc {r.returncode}, outputs identical {got == want}, temps {temps}, "
          f"cache tmp {tmp_left}")
print(f"{sum(results)}/{len(results)} trials: rerun complete and byte-identical")
shutil.rmtree(BASE, ignore_errors=True)
sys.exit(0 if all(results) else 1)
