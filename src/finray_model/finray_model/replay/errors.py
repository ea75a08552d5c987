"""The exception class of the bag side of finray_model (bag types, recorder, replay)."""
from __future__ import annotations

from finray_model.frem.chain import ChainError

__all__ = ["ReplayError"]


class ReplayError(ChainError):
    """A bag cannot be written, opened or used: the message names the path and what is missing.

    A subclass of the package's one exception class (``FremError`` = ``ChainError``), so
    ``except FremError`` catches every finray_model error.
    """
