"""Errors a user can cause. The CLI prints these as one clear message and exits nonzero."""


class RollgenError(Exception):
    """Base class of every error caused by user input or the user's environment."""

    exit_code = 2


class SpecError(RollgenError):
    """A hand spec is malformed; ``path`` names the offending field (``fingers[1].joints[0]``)."""

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


class AssemblyError(RollgenError):
    """The initial grasp cannot be assembled (the contact constraints have no nearby solution)."""


class ToolchainError(RollgenError):
    """A compiler or other external tool is missing or failed."""


class SingularError(RollgenError):
    """A configuration is singular (J-bar block, G G^T, or rolling curvature sum)."""
