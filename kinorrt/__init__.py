"""kinorrt: optimal kinodynamic motion planning with generated closed-form steering.

The runtime never imports sympy or the generator; it loads artifacts from ``generated/``.
"""
from kinorrt.errors import ArtifactError, BuildError, KinorrtError, ProblemError, SpecError
from kinorrt.steering.model import Model, SteerBatch, load_model

__all__ = ["ArtifactError", "BuildError", "KinorrtError", "ProblemError", "SpecError",
           "Model", "SteerBatch", "load_model"]
__version__ = "0.1.0"
