"""Exceptions raised by musculax."""


class ModelError(ValueError):
    """A model description is invalid; the message names the offending element."""


class MotionError(ValueError):
    """A motion or storage file is invalid; the message names the column or row."""


class IntegrationError(RuntimeError):
    """A forward integration could not reach its final time (adaptive stepping ran out of
    ``max_steps``); the message names the time reached."""
