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
