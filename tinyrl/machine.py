"""Where a number was made: the machine fingerprint that every run config and evaluation record carries.

A float32 result is a function of more than the code and the seed. Three things on the machine decide
its last bits, and a chaotic environment (the walker over 1,600 steps) turns one last bit into another
episode:

- **the BLAS kernel.** OpenBLAS picks a matrix-product kernel per CPU at load time (SkylakeX with
  AVX-512, Haswell with AVX2, Zen, Neoverse on arm64...), and each sums a dot product in its own order;
- **NumPy's SIMD level.** NumPy compiles its elementwise loops (``tanh``, ``exp``, ...) for several
  instruction sets and dispatches to the best one the CPU has (``numpy.show_runtime()`` lists them);
- **the thread count.** Two BLAS threads split a product in two and add the halves: another order.

``fingerprint()`` records all three with the CPU and the versions of the packages that compute a
return (NumPy, the physics engines, gymnasium). ``numeric_key(fp)`` keeps only what decides the bits.
Two records with the same key were computed on the same numeric path, so a re-run must reproduce every
digit; across keys, only a statistic chosen for it may be compared (``tests/test_results.py``).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from importlib import metadata

# What decides the bits of a float32 re-run (see the module docstring). The CPU model is part of it:
# two CPUs that pick the same kernels are probably the same path, but "probably" is not a reason to
# demand every digit.
NUMERIC_FIELDS = ("arch", "cpu", "numpy_simd", "blas", "blas_kernel", "blas_version", "blas_threads",
                  "numpy", "gymnasium", "box2d", "mujoco")
PACKAGES = {"numpy": "numpy", "gymnasium": "gymnasium", "box2d": "Box2D", "mujoco": "mujoco"}


def cpu_model() -> str:
    """The CPU's marketing name: /proc/cpuinfo on Linux, sysctl on macOS, else what platform knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("model name", "Model")):         # x86 / arm64 spellings
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    if platform.system() == "Darwin":
        import subprocess
        try:
            return subprocess.run(["sysctl", "-n", "machdep.cpu.brand_string"], capture_output=True,
                                  text=True, timeout=5).stdout.strip() or platform.machine()
        except (OSError, subprocess.SubprocessError):
            pass
    return platform.processor() or platform.machine()


def numpy_simd() -> list[str]:
    """NumPy's dispatch targets that this process uses (``numpy.show_runtime()``'s "found"): the CPU's
    features, less any turned off with NPY_DISABLE_CPU_FEATURES."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:                                                # NumPy < 2
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    return [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]


def blas_info() -> dict:
    """NumPy's BLAS as threadpoolctl sees it: library, kernel ("architecture"), version, threads."""
    import numpy  # noqa: F401  (threadpoolctl reports only libraries already loaded)
    from threadpoolctl import threadpool_info
    for lib in threadpool_info():
        if lib.get("user_api") == "blas":
            return {"blas": lib.get("internal_api"), "blas_kernel": lib.get("architecture"),
                    "blas_version": lib.get("version"), "blas_threads": lib.get("num_threads")}
    return {"blas": None, "blas_kernel": None, "blas_version": None, "blas_threads": None}


def package_version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def fingerprint() -> dict:
    """Everything about this process that decides a float32 result's bits, plus what helps a reader
    (Python, the OS, the thread variables as set). ``key`` is ``numeric_key`` of the rest."""
    fp = {"arch": platform.machine(), "cpu": cpu_model(), "numpy_simd": numpy_simd(), **blas_info(),
          **{name: package_version(dist) for name, dist in PACKAGES.items()},
          "python": platform.python_version(), "platform": platform.platform(),
          "thread_variables": {v: os.environ[v] for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                           "MKL_NUM_THREADS", "NPY_DISABLE_CPU_FEATURES")
                               if v in os.environ}}
    fp["key"] = numeric_key(fp)
    return fp


def numeric_key(fp: dict) -> str | None:
    """A short hash of the fields that decide the bits, or None when any is unknown (a record made
    before fingerprints existed): None never equals another key, so such a record is never held to
    every digit."""
    if not isinstance(fp, dict) or any(fp.get(name) is None for name in NUMERIC_FIELDS):
        return None
    fields = {name: fp[name] for name in NUMERIC_FIELDS}
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]


def same_path_as(record: dict, fp: dict | None = None) -> bool:
    """Was ``record`` (an evaluation record: tinyrl eval --out) made, or reproduced to every digit, on a
    machine with this one's numeric path (``fp``, default this process's fingerprint)? Only then may a
    re-run be held to every digit of it."""
    here = numeric_key(fp if fp is not None else fingerprint())
    made = record.get("machine") if isinstance(record.get("machine"), dict) else {}
    keys = {made.get("key")} | {r.get("machine", {}).get("key") for r in record.get("reproduced", [])}
    return here is not None and here in keys


def describe(fp: dict) -> str:
    """One line for a reader: 'Intel Xeon …, x86_64, NumPy SIMD X86_V3+X86_V4, OpenBLAS SkylakeX, 1 thread'."""
    if not isinstance(fp, dict) or fp.get("cpu") is None:
        return "unknown machine"
    simd = fp.get("numpy_simd")
    simd = "unknown" if simd is None else "+".join(simd) or "baseline only"
    blas = f"{fp['blas']} {fp.get('blas_kernel')} kernel" if fp.get("blas") else "BLAS kernel unknown"
    threads = fp.get("blas_threads")
    return (f"{fp['cpu']}, {fp.get('arch')}, NumPy {fp.get('numpy')} SIMD {simd}, {blas}, "
            f"{threads} BLAS thread{'s' if threads != 1 else ''}")
