import os

# One BLAS thread per test process: the suite's numbers don't depend on it and this keeps runs steady.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
