"""SPH ice melting with a particle air model (Domaradzki & Martyn 2014).

The solver's numba passes run on OpenMP threads. OpenMP's default lets idle
threads spin between the ~10 parallel passes of a step, which on a loaded
2-core machine doubled the CPU time of a two-thread step (115 vs 64 ms, 60k
fluid particles) and made it slower in wall time than one thread; passive
waiting costs one thread's CPU time. So ``OMP_WAIT_POLICY`` defaults to
``PASSIVE`` here unless set by the user (it must be set before the OpenMP
runtime starts, so it has no effect when another library loaded it first).
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
