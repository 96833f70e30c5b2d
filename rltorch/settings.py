"""Declared settings: a config key's default, its allowed values and whether it shapes saved state,
all on the dataclass field that declares it (no torch, no Hydra).

``setting(0.98, UNIT)`` is a float in [0, 1]; ``setting("adam", choices=OPTIMIZERS, state=True)`` a
choice that the checkpoint fingerprint records (a checkpoint written under another value is refused).
A subclass that only changes a default (``gamma: float = 0.99``) keeps the rule of the field it
overrides: :func:`field_rule` looks it up along the MRO. The training app checks every composed
value against these rules (``rltorch.training.config.validate_values``) before anything is built.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from rltorch.errors import ConfigError

_METADATA = "rltorch"
MISSING = "???"  # OmegaConf's marker of a required value (without importing OmegaConf)

# A range is (low, high, low_open, high_open); None bounds are open ends.
ANY = (None, None, False, False)
AT_LEAST_0 = (0, None, False, False)
AT_LEAST_1 = (1, None, False, False)
AT_LEAST_2 = (2, None, False, False)
POSITIVE = (0, None, True, False)
UNIT = (0, 1, False, False)
UNIT_OPEN_LOW = (0, 1, True, False)


@dataclasses.dataclass(frozen=True)
class Rule:
    """What a key allows: a numeric range, a tuple of choices, or free text; ``state``: it shapes
    the saved state (part of the checkpoint fingerprint)."""

    range: tuple | None = None
    choices: tuple[str, ...] | None = None
    free_text: bool = False
    state: bool = False

    def describe(self) -> str:
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        low, high, low_open, high_open = self.range or ANY
        if low is None and high is None:
            return "a finite number"
        if high is None:
            return f"{'>' if low_open else '>='} {low}"
        return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"

    def check(self, key: str, value) -> None:
        """Raises ConfigError naming ``key`` when ``value`` breaks the rule (lists: every item)."""
        if value is None or self.free_text:
            return
        if self.choices is not None:
            if value not in self.choices:
                raise ConfigError(f"{key}={value!r} is not one of {list(self.choices)}")
            return
        low, high, low_open, high_open = self.range or ANY
        items = value if hasattr(value, "__iter__") and not isinstance(value, str) else [value]
        for item in items:
            number = float(item)
            ok = math.isfinite(number)
            ok = ok and (low is None or (number > low if low_open else number >= low))
            ok = ok and (high is None or (number < high if high_open else number <= high))
            if not ok:
                raise ConfigError(f"{key} must be {self.describe()}, got {item!r}")


def setting(
    default: Any = MISSING,
    range: tuple | None = None,  # noqa: A002 (the word the rule uses)
    *,
    choices: tuple[str, ...] | None = None,
    free_text: bool = False,
    state: bool = False,
    factory=None,
):
    """A dataclass field carrying its :class:`Rule` (``factory``: a default_factory for lists)."""
    metadata = {_METADATA: Rule(range, None if choices is None else tuple(choices), free_text, state)}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def field_rule(schema: type, name: str) -> Rule | None:
    """The rule of ``schema.name``, from the nearest class in the MRO that declares one."""
    for cls in schema.__mro__:
        declared = getattr(cls, "__dataclass_fields__", {}).get(name)
        if declared is not None and _METADATA in declared.metadata:
            return declared.metadata[_METADATA]
    return None


def _kind(field: dataclasses.Field) -> str:
    return str(field.type).replace(" | None", "")


NUMERIC_TYPES = ("int", "float", "list[int]", "list[float]")


def numeric_fields(schema: type) -> list[str]:
    """Names of a schema's int / float / list-of-numbers fields (each needs a range)."""
    return [f.name for f in dataclasses.fields(schema) if _kind(f) in NUMERIC_TYPES]


def text_fields(schema: type) -> list[str]:
    """Names of a schema's str fields (each needs choices or ``free_text``)."""
    return [f.name for f in dataclasses.fields(schema) if _kind(f) == "str"]


def nested_schemas(schema: type) -> dict[str, type]:
    """The fields of ``schema`` that are schemas themselves (``her``, ``exploration``), by name."""
    found = {}
    for f in dataclasses.fields(schema):
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
            if dataclasses.is_dataclass(default):
                found[f.name] = type(default)
    return found


def state_keys(schema: type, prefix: str = "") -> list[str]:
    """Dotted keys of ``schema`` (nested schemas included) whose rule has ``state=True``."""
    keys = [
        f"{prefix}{f.name}"
        for f in dataclasses.fields(schema)
        if (r := field_rule(schema, f.name)) and r.state
    ]
    for name, child in nested_schemas(schema).items():
        keys += state_keys(child, f"{prefix}{name}.")
    return keys


def validate(schema: type, node, prefix: str = "") -> None:
    """Checks every value of ``node`` (a mapping shaped like ``schema``: a dataclass instance's
    dict, a DictConfig) against its field's rule, nested schemas included; the first bad one is a
    ConfigError naming ``prefix + key``."""
    nested = nested_schemas(schema)
    for f in dataclasses.fields(schema):
        value = node.get(f.name) if hasattr(node, "get") else getattr(node, f.name, None)
        if value is None:
            continue
        if f.name in nested:
            validate(nested[f.name], value, f"{prefix}{f.name}.")
            continue
        rule = field_rule(schema, f.name)
        if rule is not None and f.name in (*numeric_fields(schema), *text_fields(schema)):
            rule.check(f"{prefix}{f.name}", value)
