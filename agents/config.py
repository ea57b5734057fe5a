"""What every model config dataclass shares: JSON round trips with a clear error for unknown
keys (lists from JSON become tuples where the field is a tuple), and ``with_`` for overrides."""

from __future__ import annotations

import json
from dataclasses import asdict, fields, replace
from typing import Any, TypeVar

C = TypeVar("C", bound="ConfigMixin")


class ConfigMixin:
    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls: type[C], data: dict[str, Any]) -> C:
        known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"unknown {cls.__name__} keys {unknown}; valid: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) and "tuple" in str(known[k].type)
                      else v for k, v in data.items()})

    def with_(self: C, **changes: Any) -> C:
        return replace(self, **changes)  # type: ignore[type-var]
