"""Nested overrides of frozen dataclass configs (the scripts' `--wbc '{"walk": {...}}'` options)."""

from __future__ import annotations

from dataclasses import fields, is_dataclass, replace
from typing import Any, TypeVar

ConfigT = TypeVar("ConfigT")


def with_overrides(config: ConfigT, overrides: dict[str, Any]) -> ConfigT:
    """`config` (a dataclass instance) with `overrides` applied: a dict given for a field that is
    itself a dataclass overrides that one's fields. ValueError names unknown fields; the config's
    own checks (`__post_init__`) raise as they do."""
    if not is_dataclass(config):
        raise ValueError(f"cannot override fields of {type(config).__name__}: not a dataclass")
    names = {f.name for f in fields(config)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown fields of {type(config).__name__}: {', '.join(unknown)}")
    values = {name: (with_overrides(getattr(config, name), value)
                     if isinstance(value, dict) and is_dataclass(getattr(config, name)) else value)
              for name, value in overrides.items()}
    return replace(config, **values)
