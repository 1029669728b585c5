"""Frozen dataclasses that are JAX pytrees, without a flax dependency.

``@pytree_dataclass`` makes every field a pytree leaf (traced) unless it is declared with
``static_field()``, in which case it is part of the tree structure (hashed, not traced).
Instances are immutable; update them with ``.replace(field=value)``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is static structure, not a traced leaf."""
    metadata = dict(kwargs.pop("metadata", {}))
    metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


def pytree_dataclass(cls: type) -> type:
    """Decorate ``cls`` as a frozen dataclass registered as a pytree with ``.replace``."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
    cls.replace = lambda self, **changes: dataclasses.replace(self, **changes)
    return cls
