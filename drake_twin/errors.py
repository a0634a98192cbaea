"""The error hierarchy. Every error the package raises on bad input derives from
:class:`DrakeTwinError`; the CLI turns them into a message and a non-zero exit."""

from __future__ import annotations


class DrakeTwinError(Exception):
    """Base class of all drake_twin errors. ``exit_code`` is what the CLI returns."""

    exit_code = 1


class ConfigError(DrakeTwinError):
    """A configuration file or value is malformed (unknown key, wrong type, bad choice)."""

    exit_code = 2


class EpisodeError(DrakeTwinError):
    """An Episode folder is missing files or is inconsistent."""

    exit_code = 3


class PlanFormatError(DrakeTwinError):
    """A plan.json does not follow the Plan format."""

    exit_code = 3


class ScenarioError(DrakeTwinError):
    """A world scenario file is malformed or names unknown objects."""

    exit_code = 3


class ModelError(DrakeTwinError):
    """A robot or object model is missing or inconsistent."""

    exit_code = 3


class AdapterUnavailableError(DrakeTwinError):
    """A configured adapter cannot be constructed: package, weights or server missing."""

    exit_code = 4


class InstructionParseError(DrakeTwinError):
    """An instruction sentence could not be turned into a TaskSpec."""

    exit_code = 5


class GroundingError(DrakeTwinError):
    """A TaskSpec object could not be matched to exactly one observed segment."""

    exit_code = 5


class VLMError(DrakeTwinError):
    """A VLM server failed or answered something that does not parse."""

    exit_code = 6


class PlanningError(DrakeTwinError):
    """No feasible grasp, placement or trajectory was found."""

    exit_code = 7


def choices(names) -> str:
    """Format valid choices for an error message: ``'a', 'b', 'c'``."""
    return ", ".join(repr(n) for n in sorted(names))
