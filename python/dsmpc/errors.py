"""The exceptions of dsmpc.

Every message is the library's own, the same text the ``dsmpc`` command line prints after
``error:``: the key it is about, then the reason (``controller.horizon: must be at least 1``).
See ``docs/errors.md`` for the catalogue.
"""

from __future__ import annotations


class DsmpcError(Exception):
    """Base class of the errors raised by dsmpc.

    ``str(err)`` is the library's ``key: reason`` message; ``err.key`` is the scenario key it
    is about (``"controller.horizon"``), or None when the message names none (a file that
    cannot be read, a design error that names several rows).
    """

    key: str | None = None


class ScenarioError(DsmpcError, ValueError):
    """The scenario (file, dict or an argument such as ``runs``) is invalid: exit status 2 in
    the command line."""


class DesignError(DsmpcError, ValueError):
    """The offline design cannot be built from the scenario (e.g. the tightened constraints
    are empty): exit status 2 in the command line."""


class IdentifyError(DsmpcError, ValueError):
    """Identification from data failed: bad data (the line and column are named), poor
    excitation (the direction is named) or a setting out of range (exit status 2 in the
    command line)."""


class ControllerError(DsmpcError, RuntimeError):
    """A controller failed online (exit status 1 in the command line). For a NaN or infinite
    measurement, ``err.safe_input`` is the input the controller chose instead (U's Chebyshev
    centre)."""


class NotRunError(DsmpcError, ValueError):
    """Controllers asked for by name cannot be run on this scenario (exit status 3 in the
    command line); ``run_study(..., allow_skip=True)`` runs the others and warns with
    :class:`SkippedWarning`."""


class MergeError(DsmpcError, ValueError):
    """Shards that are not the parts of one study (another scenario, overrides, seed or
    ``keep``; a shard missing or given twice; edited results), as ``dsmpc merge`` refuses
    them (exit status 2 in the command line)."""


class SkippedWarning(UserWarning):
    """A controller of the study was not run (not applicable to the scenario); the reason is
    the message and ``run_study(...)["skipped"]``."""


class SetpointWarning(UserWarning):
    """A setpoint of the scenario's reference schedule that a controller cannot reach after
    its tightening: the loop settles at the closest admissible steady state, with an offset
    (``Design.admissible_setpoints`` has the range; ``Controller.setpoint_admissible`` says it
    per step)."""


__all__ = [
    "DsmpcError",
    "ScenarioError",
    "DesignError",
    "IdentifyError",
    "ControllerError",
    "MergeError",
    "NotRunError",
    "SetpointWarning",
    "SkippedWarning",
]
