"""Registries: short names -> classes, the same strings as the Hydra config options."""
from __future__ import annotations

import inspect
from typing import Any, Callable, Generic, TypeVar

from rotlearn.errors import UnknownNameError, UnknownOptionError

T = TypeVar("T")


class Registry(Generic[T]):
    """Maps a short name to a class or factory.

    >>> REPS = Registry("representation")
    >>> @REPS.register("A")
    ... class ARep: ...
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, Callable[..., T]] = {}

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        def decorator(obj: Callable[..., T]) -> Callable[..., T]:
            if name in self._entries:
                raise KeyError(f"{self.kind} {name!r} is registered twice ({self._entries[name]!r} and {obj!r})")
            self._entries[name] = obj
            obj.registry_name = name  # type: ignore[attr-defined]
            return obj

        return decorator

    def get(self, name: str) -> Callable[..., T]:
        try:
            return self._entries[name]
        except KeyError:
            raise UnknownNameError(f"unknown {self.kind} {name!r}; valid names: {', '.join(self.names())}") from None

    def build(self, name: str, **kwargs: Any) -> T:
        """Instantiate entry ``name`` with ``kwargs``; an option it does not take is an
        :class:`~rotlearn.errors.UnknownOptionError` (a ``TypeError``) naming it."""
        factory = self.get(name)
        params = inspect.signature(factory).parameters.values()
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            valid = [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
            unknown = sorted(set(kwargs) - set(valid))
            if unknown:
                raise UnknownOptionError(f"{self.kind} {name!r} has no option {', '.join(map(repr, unknown))}; "
                                f"its options: {', '.join(valid) or 'none'}")
        return factory(**kwargs)

    def names(self) -> list[str]:
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {self.names()})"
