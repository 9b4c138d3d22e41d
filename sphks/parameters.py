"""Parameters declared once: a typed dataclass field carries its unit, allowed values,
default, meaning, config section and, where a sweep may vary it, its sweep list.

``parameter(...)`` is the field; ``keys_of`` turns a dataclass's declarations into the
config's ``Key`` entries (schema, validation and the generated reference all read those),
``sweep_keys_of`` into a sweep's list keys. Every kind of allowed range is one ``Rule``
below (its check and the text an error and the reference show), so each validation rule is
written in one place. Plain Python: no JAX, no other sphks module.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable

NUMBER = (int, float)
"""A config number: an integer or a float (true/false are refused)."""


@dataclass(frozen=True)
class Rule:
    """What a config value may be: its Python type, a check and the text naming what is
    allowed (shown in errors and in the reference)."""

    kind: type | tuple
    check: Callable[[Any], bool] | None
    allowed: str = ""


def _is_number(v) -> bool:
    return isinstance(v, NUMBER) and not isinstance(v, bool) and math.isfinite(v)


def positive() -> Rule:
    """A finite number > 0."""
    return Rule(NUMBER, lambda v: v > 0 and math.isfinite(v), "a number > 0")


def number_range(lo, hi, lo_open=False, hi_open=False) -> Rule:
    """A finite number in [lo, hi], each end closed unless ``*_open``."""
    def check(v):
        above = v > lo if lo_open else v >= lo
        below = v < hi if hi_open else v <= hi
        return above and below and math.isfinite(v)

    lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
    return Rule(NUMBER, check, f"a number in {lb}{lo}, {hi}{rb}")


def integer(lo: int, hi: int | None = None) -> Rule:
    """An integer >= lo (and <= hi when given)."""
    if hi is None:
        return Rule(int, lambda v: v >= lo, f"an integer >= {lo}")
    return Rule(int, lambda v: lo <= v <= hi, f"an integer in [{lo}, {hi}]")


def choice(options: tuple) -> Rule:
    """One of ``options`` (their type is the value's)."""
    return Rule(type(options[0]), lambda v: v in options,
                "one of " + ", ".join(map(repr, options)))


def subset(options: tuple) -> Rule:
    """A non-empty list of members of ``options``."""
    return Rule(list, lambda v: len(v) > 0 and all(p in options for p in v),
                "a non-empty list of " + ", ".join(map(repr, options)))


def numbers(lo, hi, allowed: str, closed: bool = False) -> Rule:
    """A non-empty list of finite numbers, each in the open interval (lo, hi) (``closed``:
    in [lo, hi])."""
    return Rule(list, lambda v: list_of_numbers(v, lo, hi, closed), allowed)


def list_of_numbers(v, lo, hi, closed: bool = False) -> bool:
    """``v`` is a non-empty list of finite numbers, each in (lo, hi) (``closed``: [lo, hi])."""
    return len(v) > 0 and all(_is_number(c) and (lo <= c <= hi if closed else lo < c < hi)
                              for c in v)


def increasing_pair() -> Rule:
    """[low, high]: two finite numbers, low < high."""
    return Rule(list, lambda v: len(v) == 2 and all(_is_number(c) for c in v) and v[0] < v[1],
                "a list [low, high] of numbers, low < high")


def finite_numbers(allowed: str) -> Rule:
    """A list of finite numbers (its length is checked against the case elsewhere)."""
    return Rule(list, lambda v: all(_is_number(c) for c in v), allowed)


def finite(allowed: str) -> Rule:
    """A finite number; ``allowed`` names the bound the config checks against the case."""
    return Rule(NUMBER, math.isfinite, allowed)


def non_empty_path() -> Rule:
    return Rule(str, lambda v: len(v) > 0, "a non-empty path")


def flag() -> Rule:
    """True or false."""
    return Rule(bool, None)


@dataclass(frozen=True)
class Key:
    """One configuration key: Python type, default (None: optional/automatic), check, doc."""

    kind: type | tuple
    default: Any
    doc: str
    unit: str = ""
    check: Callable[[Any], bool] | None = None
    allowed: str = ""

    @classmethod
    def of(cls, rule: Rule, default: Any, doc: str, unit: str = "") -> "Key":
        return cls(rule.kind, default, doc, unit, rule.check, rule.allowed)


@dataclass(frozen=True)
class Declaration:
    """A parameter's declaration (``parameter``): see there."""

    doc: str
    rule: Rule
    unit: str
    section: str | None
    sweep: Rule | None
    sweep_doc: str


def parameter(default: Any = dataclasses.MISSING, *, doc: str, rule: Rule, unit: str = "",
              section: str | None = None, sweep: Rule | None = None, sweep_doc: str = ""):
    """A dataclass field declared once: its default, meaning, unit (SI) and allowed values
    (``rule``); ``section``: the config section that sets it (None: none does); ``sweep``
    (with ``sweep_doc``): the rule of a sweep's list of its values, if a sweep varies it.
    A field without a default is None ("automatic") in the config."""
    meta = {"parameter": Declaration(doc, rule, unit, section, sweep, sweep_doc)}
    return dataclasses.field(default=default, metadata=meta)


def declarations(cls) -> dict[str, Declaration]:
    """The declared fields of dataclass ``cls``, in field order."""
    return {f.name: f.metadata["parameter"] for f in dataclasses.fields(cls)
            if "parameter" in f.metadata}


def _config_default(field: dataclasses.Field, kind) -> Any:
    if field.default is dataclasses.MISSING:
        return None
    if kind is list and isinstance(field.default, tuple):
        return list(field.default)
    return field.default


def check_fields(instance) -> None:
    """Raise ``ValueError("section.name = value: allowed")`` for the first declared field of
    a dataclass instance that its rule refuses (None, "automatic", passes): the config's
    checks for an object built without a config."""
    for name, d in declarations(type(instance)).items():
        value = getattr(instance, name)
        if value is None or d.rule.check is None:
            continue
        try:
            allowed = d.rule.check(value)
        except TypeError:
            allowed = False
        if not allowed:
            key = f"{d.section}.{name}" if d.section else name
            raise ValueError(f"{key} = {value!r}: {d.rule.allowed}")


def keys_of(cls, section: str) -> dict[str, Key]:
    """The config keys of ``section`` that dataclass ``cls`` declares, in field order."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    return {name: Key.of(d.rule, _config_default(fields[name], d.rule.kind), d.doc, d.unit)
            for name, d in declarations(cls).items() if d.section == section}


def sweep_keys_of(cls) -> dict[str, Key]:
    """A sweep's list keys for the fields of ``cls`` that a sweep may vary (default: none,
    the base value)."""
    return {name: Key.of(d.sweep, None, d.sweep_doc, d.unit)
            for name, d in declarations(cls).items() if d.sweep is not None}
