"""Run every benchmark in bench/ one after another (each prints its own ratios)."""
import subprocess
import sys
from pathlib import Path

BENCHES = ("bench_sim.py", "bench_safety.py", "bench_decoding.py", "bench_mission.py", "bench_hardware_latency.py")

if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    failed = 0
    for name in BENCHES:
        print(f"\n=== {name} ===", flush=True)
        failed |= subprocess.call([sys.executable, str(here / name)])
    sys.exit(1 if failed else 0)
