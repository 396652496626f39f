"""kinorrt: optimal kinodynamic motion planning with generated closed-form steering.

The runtime never imports sympy or the generator; it loads artifacts from ``generated/``.
"""
from kinorrt.errors import (ArtifactError, BuildError, CampaignError, ConfigError,
                            DerivationError, GeometryError, KinorrtError, OutputError,
                            ProblemError, SettingsError, SpecError, TrajectoryError, UsageError)
from kinorrt.steering.model import Model, SteerBatch, load_model
# the C passes of the K(t) table search, registered with the steering layer (which cannot
# import the kernels): any import of kinorrt runs this, so Model.steer uses them when the
# kernels are available and on (KINORRT_KERNELS)
from kinorrt.kernels import ktable as _ktable  # noqa: F401,E402

__all__ = ["ArtifactError", "BuildError", "CampaignError", "ConfigError", "DerivationError",
           "GeometryError", "KinorrtError", "OutputError", "ProblemError", "SettingsError",
           "SpecError", "TrajectoryError", "UsageError", "Model", "SteerBatch", "load_model"]
__version__ = "0.1.0"
