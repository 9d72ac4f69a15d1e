"""Registries: the one place a kind of pluggable piece is looked up by name.

Plants, steering actuators, controllers, tire models, path trackers and batch
backends each have one :class:`Registry`. A new piece is a class in a file of its own
plus one line that adds an instance to its registry; nothing else in the package tests
for its name. The command line offers exactly the registered names.

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Toy:
...     name: str = "toy"
>>> toys = Registry("toy")
>>> _ = toys.add(Toy())
>>> toys["toy"].name, toys.names()
('toy', ('toy',))
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Generic, Protocol, TypeVar

from .errors import ParameterError

__all__ = ["Named", "Registry"]


class Named(Protocol):
    """Anything with a ``name`` (the key it is registered and chosen by)."""

    @property
    def name(self) -> str: ...


T = TypeVar("T", bound=Named)


class Registry(Generic[T]):
    """Named pieces of one kind, in the order they were added.

    Parameters
    ----------
    kind : str
        What the pieces are (``"plant"``), for error messages.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._items: dict[str, T] = {}

    def add(self, item: T, *, replace: bool = False) -> T:
        """Register ``item`` under ``item.name``; refuse a name taken unless ``replace``."""
        name = item.name
        if not isinstance(name, str) or not name:
            raise ParameterError(f"{self.kind}.name", name, "a non-empty string")
        if name in self._items and not replace:
            raise ParameterError(
                f"{self.kind}.name", name, f"a name not taken yet (taken: {', '.join(self._items)})"
            )
        self._items[name] = item
        return item

    def remove(self, name: str) -> None:
        """Unregister ``name`` (for tests that add a piece of their own)."""
        self._items.pop(name, None)

    def __getitem__(self, name: str) -> T:
        try:
            return self._items[name]
        except (KeyError, TypeError):
            raise ParameterError(
                self.kind, name, "one of " + ", ".join(f'"{n}"' for n in self._items)
            ) from None

    def resolve(self, item: str | T) -> T:
        """The piece registered as ``item``, or ``item`` itself if it is a piece already."""
        return self[item] if isinstance(item, str) else item

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[T]:
        return iter(self._items.values())

    def __len__(self) -> int:
        return len(self._items)

    def names(self) -> tuple[str, ...]:
        """The registered names, in the order they were added."""
        return tuple(self._items)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self._items)})"
