"""swam-pipeline: SWAM, a spatial-perceiving world action model for goal-conditioned visual navigation."""

import os

# OpenMP's default spin-waiting makes torch 20-70x slower on a small machine when another process
# holds a core (measured on 2 cores: a VAE step 0.36 s with passive waiting, 7.3 s without).
# Must be set before torch loads; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
