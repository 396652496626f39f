"""Steering: generated closed-form artifacts loaded as a `Model` (`model`), the compile cache
and artifact checks (`artifacts`), and the scipy reference route (`numeric`)."""
from kinorrt.steering.model import Model, SteerBatch, load_model

__all__ = ["Model", "SteerBatch", "load_model"]
