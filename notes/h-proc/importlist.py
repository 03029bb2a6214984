# ruff: noqa
# Measurement script of notes/h-proc.md (run with the venv python).
# python importlist.py OUTDIR: 2 bench daemons; r01 under -X importtime, dumping sys.modules after 8 s running.
import os, sys, subprocess, time
from pathlib import Path
from tools.bench.bus_fleet import BenchFleet

out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
fleet = BenchFleet(out / "fleet", 2, rate_hz=10.0, state_publish_hz=10.0)
fleet.daemons["r00"].start()
wrapper = """
import os, sys, types
if os.environ.get("STUB"):
    m = types.ModuleType("importlib.metadata")
    class PackageNotFoundError(ModuleNotFoundError): pass
    m.PackageNotFoundError = PackageNotFoundError
    m.version = lambda n: "1.0"
    m.entry_points = lambda **k: ()
    sys.modules["importlib.metadata"] = m
import sys, threading, os, time
def dump():
    time.sleep(8)
    open(sys.argv[2], 'w').write('\\n'.join(sorted(sys.modules)))
    open(sys.argv[2]+".status","w").write(open("/proc/self/status").read()); open(sys.argv[2]+".smaps","w").write(open("/proc/self/smaps").read())
    os._exit(0)
threading.Thread(target=dump, daemon=True).start()
from swarmd.cli import main
main(['run', '--config', sys.argv[1]])
"""
with open(out / "importtime.txt", "w") as err:
    p = subprocess.run(
        [
            sys.executable,
            "-X",
            "importtime",
            "-c",
            wrapper,
            str(fleet.root / "r01.toml"),
            str(out / "modules.txt"),
        ],
        stderr=err,
    )
fleet.stop()
print("exit", p.returncode)
