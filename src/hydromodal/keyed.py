"""The old dict access on typed results that used to be dicts (model-notes §38.3)."""

from __future__ import annotations


class KeyedFields:
    """Mixin for a dataclass: ``obj["name"]``, ``"name" in obj`` and ``obj.get`` answer
    with its fields, for callers that still read the dict it replaced."""

    __slots__ = ()

    def __getitem__(self, key: str):
        if key not in self.__dataclass_fields__:
            raise KeyError(key)
        return getattr(self, key)

    def __contains__(self, key: str) -> bool:
        return key in self.__dataclass_fields__

    def get(self, key: str, default=None):
        return getattr(self, key) if key in self.__dataclass_fields__ else default

    def keys(self):
        return self.__dataclass_fields__.keys()
