"""The root exception of lerobot_tact."""


class TactError(ValueError):
    """Raised for bad input or configuration anywhere in lerobot_tact.

    Subclasses ``ValueError`` so callers that already catch bad values keep working.
    """
