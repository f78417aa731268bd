"""The project's own error types.

Every problem caused by user input (a file, a config field, a checkpoint) is
raised as a :class:`RealMiniError` subclass whose message names the file or
field and the fix. The CLI prints that one line and exits non-zero; only
``--debug`` shows a traceback.
"""

from __future__ import annotations


class RealMiniError(Exception):
    """Base class: a user-facing problem with a one-line explanation."""


class FormatError(RealMiniError):
    """A scan, label or index file that does not follow its format."""


class ConfigError(RealMiniError):
    """A config with an unknown key, a wrong type or an impossible value."""


class ResumeMismatch(ConfigError):
    """A ``--resume`` of a run that was started with another config or data."""


class CheckpointError(RealMiniError):
    """A checkpoint that is corrupted, untrusted or of another shape."""


class RenderError(RealMiniError):
    """No way to produce an image (neither Open3D nor the fallback)."""
