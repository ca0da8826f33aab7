"""Plant families (:mod:`decosim.family`): one package per kind of plant, registered on import."""

__all__: list[str] = []
