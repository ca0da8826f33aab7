"""Decentralised controllers and observers: Python units that see only their own signals."""

from decosim.controllers.ismc import IsmcController, IsmcParameters, mu_from_bounds

__all__ = ["IsmcController", "IsmcParameters", "mu_from_bounds"]
