import os

# Tiny matrices everywhere: BLAS threads only cost (see companion/__init__.py).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
