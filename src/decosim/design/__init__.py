"""LMI designs of the thesis, one module per chapter/algorithm family."""

from decosim.design._lmi import DEFAULT_MARGIN, DesignResult

__all__ = ["DEFAULT_MARGIN", "DesignResult"]
