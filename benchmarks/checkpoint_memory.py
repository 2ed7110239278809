"""Resident memory left behind by checkpoints of a growing replay buffer: NumPy's own npz member writer
(``np.lib.format.write_array``, which copies into ``tobytes()`` chunks of up to 16 MB when the target is
a zip member) against tinyrl's (``tinyrl.checkpoint._write_array``: the array's own memory, same bytes).

A walker-sized buffer (1M transitions of obs 24, act 4) is filled 50k transitions at a time and saved
after each; VmRSS is read before and after each save. Each writer runs in its own fresh process.

    python benchmarks/checkpoint_memory.py
"""

import subprocess
import sys
import tempfile

CHILD = r'''
import sys
from pathlib import Path
import numpy as np
import tinyrl.checkpoint as C

def rss_mb():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024

if sys.argv[1] == "numpy":
    C._write_array = lambda member, array: np.lib.format.write_array(member, array, allow_pickle=False)
widths = {"obs": 24, "next_obs": 24, "action": 4, "reward": 1, "terminated": 1}
buffer = {k: np.zeros((1_000_000, w), np.float32) for k, w in widths.items()}
per_transition = 4 * sum(widths.values())
start = rss_mb()
for n in range(50_000, 300_001, 50_000):
    for a in buffer.values():
        a[:n] = 1.0
    before = rss_mb()
    C.save_npz(Path(sys.argv[2]) / "checkpoint.npz", {k: a[:n] for k, a in buffer.items()})
    print(f"  {n:>7,} transitions: RSS {before - start:6.1f} MB before the save (the buffer: "
          f"{n * per_transition / 2**20:5.1f} MB), +{rss_mb() - before:4.1f} MB after it")
'''


def main() -> int:
    for writer in ("numpy", "tinyrl"):
        print(f"{writer} writer:")
        with tempfile.TemporaryDirectory() as scratch:
            subprocess.run([sys.executable, "-c", CHILD, writer, scratch], check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
