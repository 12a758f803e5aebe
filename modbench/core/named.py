"""Things registered and looked up by name (tasks, agents): one ``Named`` table each."""

from __future__ import annotations

from typing import Generic, TypeVar

from modbench.core.errors import UnknownNameError

T = TypeVar("T")


class Named(Generic[T]):
    """A table of ``kind`` (say "task") by name; an unknown name is an ``UnknownNameError`` that
    lists the known ones."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._items: dict[str, T] = {}

    def add(self, name: str, item: T) -> None:
        self._items[name] = item

    def names(self) -> list[str]:
        return sorted(self._items)

    def get(self, name: str) -> T:
        try:
            return self._items[name]
        except KeyError:
            raise UnknownNameError(self.kind, name, self.names()) from None
