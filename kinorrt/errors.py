"""The exception hierarchy: every user-facing failure is one of these, with a message that
says which field was wrong, what was expected and what was given."""
import os


class KinorrtError(Exception):
    """Base of all kinorrt errors."""




class ArtifactError(KinorrtError, RuntimeError):
    """A generated artifact is missing, stale or altered."""


class ConfigError(KinorrtError, ValueError):
    """An environment setting (``KINORRT_*``) has a value kinorrt cannot use."""


class BuildError(KinorrtError, RuntimeError):
    """Compiling generated C failed; carries the compiler's stderr."""


class CacheError(BuildError):
    """The compile cache (``KINORRT_CACHE``) cannot be used: not a folder, not writable."""


class _FieldError(KinorrtError, ValueError):
    """A bad value of one named field (a spec or problem entry, an argument, a setting, a
    flag): ``field`` names it, ``detail`` says what was expected and what was given."""

    def __init__(self, field: str, message: str):
        self.field, self.detail = field, message
        super().__init__(f"{field}: {message}")


class SpecError(_FieldError):
    """A model spec is malformed or describes an unusable model."""


class ProblemError(_FieldError):
    """A problem file is malformed or inconsistent with its model."""


class SettingsError(_FieldError):
    """Planner settings or a budget are out of range (``step``, ``radius``, ``nodes``, ...)."""


class UsageError(_FieldError):
    """An API function was called with arguments it cannot use (a wrong shape, kind, name)."""


class DerivationError(KinorrtError, RuntimeError):
    """The generator could not derive a model's closed forms (an identity check failed, or
    the model cannot be evaluated in double precision)."""


class CampaignError(_FieldError):
    """A campaign file is malformed."""


class OutputError(_FieldError):
    """An output path (trajectory, plot, database, cache) cannot be written."""


class GeometryError(_FieldError):
    """A world, obstacle, bound box or edge given to `kinorrt.world` is malformed (a wrong
    shape, a non-finite number, lower above upper)."""


class TrajectoryError(_FieldError):
    """A trajectory file cannot be read, or is not a kinorrt trajectory of a known version."""


def checked_table(raw, field: str, known, required=(), error: type = ProblemError,
                  prefix: str | None = None) -> dict:
    """``raw`` if it is a dict with only ``known`` keys and every ``required`` one, else an
    ``error`` (a field error class: ProblemError, CampaignError, SettingsError, ...) naming
    ``field`` (unknown keys, with the known ones) or ``prefix.key`` (a missing key; prefix
    defaults to field, "" names the key bare). Problem files, campaign files and planner
    settings all check their tables with it."""
    if not isinstance(raw, dict):
        raise error(field, f"expected a table, got {raw!r}")
    unknown = set(raw) - set(known)
    if unknown:
        raise error(field, f"unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
    for key in required:
        if key not in raw:
            prefix = field if prefix is None else prefix
            raise error(f"{prefix}.{key}" if prefix else key, "required key is missing")
    return raw


_SWITCH = {"": True, "1": True, "on": True, "true": True, "yes": True,
           "0": False, "off": False, "false": False, "no": False}


def env_switch(name: str) -> bool:
    """An on/off environment setting: unset, empty or 1 / on / true / yes is on; 0 / off /
    false / no is off; any other value is a ConfigError naming the variable."""
    value = os.environ.get(name, "")
    on = _SWITCH.get(value.strip().lower())
    if on is None:
        raise ConfigError(f"{name}: expected 1/on/true/yes or 0/off/false/no, got {value!r}")
    return on
