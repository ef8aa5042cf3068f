"""One exception family for the package: every error names the file, field, scan or viewpoint."""
from __future__ import annotations


class LanaExplainError(Exception):
    """Base class of every error this package raises on purpose."""


class WorldError(LanaExplainError):
    """A navigation graph, panorama, feature store or scene is missing or malformed."""


class UnknownScanError(WorldError, KeyError):
    """A scan id that the world does not hold."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class UnknownViewpointError(WorldError, KeyError):
    """A viewpoint id that the scan does not hold."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class FeatureError(WorldError):
    """View features of the wrong shape, dtype or with non-finite values."""


class DataError(LanaExplainError):
    """Episodes, annotations, vocabularies or results files that are missing or malformed."""


class CheckpointError(LanaExplainError):
    """A checkpoint that is missing, malformed or does not match the model it is loaded into."""


class ConfigError(LanaExplainError):
    """An invalid configuration value or command-line argument."""


class RolloutError(LanaExplainError):
    """A rollout step that cannot be taken: a policy's action that is neither a candidate nor STOP,
    or action logits that are NaN / +inf."""


class ArgumentError(LanaExplainError, TypeError):
    """A public function given an argument of the wrong type (names the function and the argument)."""
