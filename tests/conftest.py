"""Suite-wide settings. The suite runs on two cores with two pytest-xdist workers; numerical
libraries must not spawn thread pools of their own, or the real-time UDP tests (which run the
service and the simulated fleet at a speedup) are starved of CPU and see false link losses."""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
