"""Exceptions raised by library code. The CLI turns them into one readable line and exit code 2."""


class DearLlavaError(Exception):
    """Base class of every error dearllava raises on purpose (bad input, missing files, ...)."""


class DataFormatError(DearLlavaError):
    """A data file is malformed. The message names the file (and line where it applies)."""


class ConfigError(DearLlavaError):
    """An option or configuration value is invalid."""


class CheckpointError(DearLlavaError):
    """A checkpoint is missing, incomplete or does not match the model it is loaded into."""


class WorldError(DearLlavaError):
    """A world description (world.json, meshes, built-in name) is invalid."""


class UnreachableGoalError(DearLlavaError):
    """A goal cannot be reached from the start on the footprint-inflated free space."""


class GroundingError(DearLlavaError):
    """Target grounding failed in a way the caller must handle (empty query, no valid depth)."""


class TargetNotFoundError(GroundingError):
    """The depth inside a grounded box supports no target, so there is no goal ("not found").

    ``reason`` says why: ``"no_valid_depth"`` (too few valid depth pixels: sky, holes) or
    ``"no_depth_mode"`` (valid depth, but no depth mode holds enough of the box's pixels).
    """

    def __init__(self, message: str, reason: str = "no_valid_depth"):
        super().__init__(message)
        self.reason = reason


ECHO_LIMIT = 80
"""At most this many characters of a user-supplied value are echoed in an error message."""


def echo(value, limit: int = ECHO_LIMIT) -> str:
    """``repr(value)`` for an error message, on one line and capped at about ``limit`` characters.

    Every message that echoes user text (a query, a command-line value, a line of a data file, a JSON
    value) goes through this, so a 10 KB query or a binary line does not flood the one-line error:
    longer text is cut and ends with ``... (N characters)``.
    """
    if isinstance(value, str):
        if len(value) <= limit:
            return repr(value)
        return f"{value[:limit]!r}... ({len(value)} characters)"
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a broken __repr__ must not replace the error being reported
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"
