"""swam-pipeline: SWAM, a spatial-perceiving world action model for goal-conditioned visual navigation."""

__version__ = "0.1.0"
