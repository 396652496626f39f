"""kinorrt: optimal kinodynamic motion planning with generated closed-form steering.

The runtime never imports sympy or the generator; it loads artifacts from ``generated/``.
"""
from kinorrt.errors import (ArtifactError, BuildError, CampaignError, ConfigError,
                            DerivationError, GeometryError, KinorrtError, OutputError,
                            ProblemError, SettingsError, SpecError, TrajectoryError, UsageError)
from kinorrt.steering.model import Model, SteerBatch, load_model

__all__ = ["ArtifactError", "BuildError", "CampaignError", "ConfigError", "DerivationError",
           "GeometryError", "KinorrtError", "OutputError", "ProblemError", "SettingsError",
           "SpecError", "TrajectoryError", "UsageError", "Model", "SteerBatch", "load_model"]
__version__ = "0.1.0"
