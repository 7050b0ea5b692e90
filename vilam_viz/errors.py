"""One exception hierarchy for the whole tool; the CLI turns any of these into one line and exit 2."""

from __future__ import annotations


class VilamError(Exception):
    """Base class of every error the tool reports to the user (never a library's own exception)."""


class ConfigError(VilamError):
    """A config file or `--set` override is invalid (unknown key, wrong type, unreadable YAML)."""


class RecordingError(VilamError):
    """A recording cannot be opened, is damaged, or lacks a topic a stage needs."""


class SimError(VilamError):
    """The simulator was given an impossible scenario or state."""


class ModelError(VilamError):
    """A model cannot be built or a checkpoint does not fit its config."""


class VlmError(VilamError):
    """The VLM endpoint, its answers or the annotation cache are unusable."""


class PlanningError(VilamError):
    """The planner was configured or called with inconsistent inputs."""


class TrainError(VilamError):
    """Training cannot start or resume (no samples, incompatible checkpoint)."""


class ReplayError(VilamError):
    """The replay engine cannot run on the given inputs."""


class EvalError(VilamError):
    """Closed-loop evaluation failed to set up or to resume."""
