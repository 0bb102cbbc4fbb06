"""One exception tree for simpact. Every message says what went wrong and how to fix it."""

from __future__ import annotations


class SimpactError(Exception):
    """Root of every error simpact raises on purpose."""


class ConfigError(SimpactError, ValueError):
    """A configuration, scene or input file is invalid."""


class ObservationError(ConfigError):
    """An RGB-D observation is malformed (shape, units, intrinsics, extrinsics)."""


class MissingDependencyError(SimpactError, ImportError):
    """An optional dependency is needed; the message names the extra to install."""


class ActionError(SimpactError, ValueError):
    """A symbolic action is malformed or infeasible.

    ``raw`` keeps the offending JSON item (or text) so that it can be shown to the VLM in a repair prompt.
    """

    def __init__(self, message: str, *, raw: object = None, index: int | None = None):
        super().__init__(message)
        self.raw = raw
        self.index = index


class ActionParseError(ActionError):
    """VLM output could not be parsed into the action space."""


class WorkspaceViolation(ActionError):
    """An action would take the gripper outside the workspace limits."""


class SimulationError(SimpactError, RuntimeError):
    """A simulator could not be built or run (not a divergence: those are failed rollouts)."""


class RenderError(SimpactError, RuntimeError):
    """Offscreen rendering is unavailable; the message names the Debian packages to install."""


class RegistryError(SimpactError, KeyError):
    """Unknown or duplicate name in a registry; the message lists the valid names."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class VLMError(SimpactError, RuntimeError):
    """A VLM call failed after retries and repairs. ``raw_text`` keeps the model's last answer."""

    def __init__(self, message: str, *, raw_text: str | None = None):
        super().__init__(message)
        self.raw_text = raw_text


class UnknownModelError(VLMError):
    """The provider does not serve the requested model (unknown or retired); the message names the override."""


class ReplayMismatch(SimpactError, LookupError):
    """A replayed run asked what its transcript does not hold: the message names the closest recorded request,
    where the two differ, and how to re-record. Never absorbed as a failed call: a replay that diverges stops."""


class BudgetExceeded(SimpactError, RuntimeError):
    """The next VLM call would exceed ``--max-calls`` or ``--max-cost-usd``: the run stopped before it, with
    everything so far kept in its run directory (rerun with a higher limit to resume)."""


class PerceptionError(SimpactError, RuntimeError):
    """Perception could not build a scene from an observation (an object not found, no table plane)."""
