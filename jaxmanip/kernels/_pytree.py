"""One dataclass helper used everywhere: frozen dataclasses registered as JAX pytrees.

Fields marked ``static()`` are metadata (hashable, part of the treedef: they decide shapes and
trigger recompilation when changed); every other field is a pytree leaf (traced under jit).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, TypeVar, cast, dataclass_transform

import jax

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T")
D = TypeVar("D", bound="DataclassInstance")


def static(**kwargs: Any) -> Any:
    """A dataclass field that is static metadata rather than a traced leaf."""
    metadata = dict(kwargs.pop("metadata", {}) or {})
    metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, static))
def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass and register it with ``jax.tree_util``."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    # dataclass() just made it one; typeshed cannot say so
    fields = dataclasses.fields(cast("type[DataclassInstance]", cls))
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def replace(obj: D, **changes: Any) -> D:
    return dataclasses.replace(obj, **changes)
