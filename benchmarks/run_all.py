"""Run every benchmark script in this folder, one after another, and exit non-zero naming each missed goal:
python benchmarks/run_all.py

A script reports a missed goal with a line starting "MISSED:" and a non-zero exit; this runner repeats those lines at
the end, so a miss cannot hide in a long log.
"""

import subprocess
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
status, missed = 0, []
for script in sorted(here.glob("bench_*.py")):
    print(f"\n=== {script.name} ===", flush=True)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    for line in proc.stdout:
        print(line, end="", flush=True)
        if line.startswith("MISSED:"):
            missed.append(f"{script.name}: {line[len('MISSED:'):].strip()}")
    code = proc.wait()
    if code and not any(m.startswith(script.name) for m in missed):
        missed.append(f"{script.name}: exited with {code}")
    status |= code
print("\n=== summary ===")
for line in missed:
    print(f"MISSED {line}")
print("every goal met" if not missed else f"{len(missed)} goal(s) missed")
sys.exit(1 if missed or status else 0)
