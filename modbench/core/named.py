"""Things registered and looked up by name (tasks, agents): one ``Named`` table each."""

from __future__ import annotations

from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from modbench.core.errors import ModbenchError, UnknownNameError

T = TypeVar("T")


@dataclass
class PluginLoad:
    """A plugin being imported (``modbench.experiments.plugins``): where it is (its file's absolute
    path, or its module name) and the (kind, name) of every registration it has made so far."""

    where: str
    registered: list[tuple[str, str]] = field(default_factory=list)


#: The plugin being imported, None otherwise: a registration made meanwhile belongs to it, and may
#: not take a name that modbench or another plugin registered.
LOADING_PLUGIN: ContextVar[PluginLoad | None] = ContextVar("modbench_loading_plugin", default=None)


class Named(Generic[T]):
    """A table of ``kind`` (say "task") by name; an unknown name is an ``UnknownNameError`` that
    lists the known ones."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._items: dict[str, T] = {}
        self._owners: dict[str, str] = {}  # name -> the plugin that registered it (``PluginLoad.where``)

    def refuse_taken(self, name: str) -> None:
        """While a plugin is imported (``LOADING_PLUGIN``): ``ModbenchError`` if ``name`` is registered
        already, by modbench or by another plugin (an edited version of the same plugin may register
        its names again)."""
        loading = LOADING_PLUGIN.get()
        if loading is None or name not in self._items or self._owners.get(name) == loading.where:
            return
        owner = self._owners.get(name)
        by = f"the plugin {owner}" if owner is not None else "modbench"
        raise ModbenchError(f"{self.kind} {name!r} is already registered by {by}; give yours another name")

    def add(self, name: str, item: T) -> None:
        self.refuse_taken(name)
        self._items[name] = item
        loading = LOADING_PLUGIN.get()
        if loading is not None:
            self._owners[name] = loading.where
            loading.registered.append((self.kind, name))

    def names(self) -> list[str]:
        return sorted(self._items)

    def get(self, name: str) -> T:
        try:
            return self._items[name]
        except KeyError:
            raise UnknownNameError(self.kind, name, self.names()) from None
