"""The settings schema: what each setting of a run, an agent or an environment allows.

Every config dataclass (an agent's ``AgentConfig`` subclass, the run's ``RunConfig``, the environment's
``EnvSpec``) lists one ``Valid`` per field in its ``VALID`` table, right below the fields. ``check_values``
is the only validator: configs check themselves with it when they are built from a dict (a config.json,
a preset, ``--set``), and a sweep checks its grid with it before any folder exists.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any


@dataclass(frozen=True)
class Valid:
    """The type and range a setting allows. Each config lists one per field in its ``VALID`` table, right
    below its fields; ``from_dict`` (how every run builds its configs) checks them, so a bad value is a
    one-line error when the run is made, before a folder exists, instead of a crash after the warm-up.

    kind    "int", "float" (finite), "bool", "str" (non-empty), "choice" (one of ``options``),
            "widths" (a non-empty list of layer widths, each an int ≥ 1), "kwargs" (a dict of keyword
            arguments: string keys, JSON values) or "parsed" (``parse(value)`` gives the canonical value
            or raises a ValueError; ``what`` says in words what it takes)
    low, high        bounds of an "int" or "float" (None: unbounded); ``open_low``/``open_high`` exclude them
    nullable         None (JSON null) is allowed too
    """

    kind: str
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    options: tuple = ()
    nullable: bool = False
    parse: Callable[[Any], Any] | None = None
    what: str = ""

    def describe(self) -> str:
        """What is allowed, in words: "an integer ≥ 1", "a number in (0, 1]", "one of 'ou', 'gaussian'"."""
        if self.kind in ("int", "float"):
            what = "an integer" if self.kind == "int" else "a number"
            lo, hi = (f"{x}" if self.kind == "int" or x is None else f"{x:g}"        # ints whole: 2**64 − 1
                      for x in (self.low, self.high))
            if self.low is not None and self.high is not None:
                text = f"{what} in {'(' if self.open_low else '['}{lo}, {hi}{')' if self.open_high else ']'}"
            elif self.low is not None:
                text = f"{what} {'>' if self.open_low else '≥'} {lo}"
            elif self.high is not None:
                text = f"{what} {'<' if self.open_high else '≤'} {hi}"
            else:
                text = f"{what} (finite)" if self.kind == "float" else what
        elif self.kind == "bool":
            text = "true or false"
        elif self.kind == "str":
            text = "a non-empty string"
        elif self.kind == "choice":
            text = "one of " + ", ".join(repr(o) for o in self.options)
        elif self.kind == "parsed":
            text = self.what
        elif self.kind == "kwargs":
            text = 'a dict of keyword arguments (e.g. {"max_episode_steps": 400})'
        else:
            text = "a list of layer widths, each an integer ≥ 1 (e.g. [256, 256])"
        return text + (", or null" if self.nullable else "")

    def check(self, name: str, value):
        """-> the value in its canonical type (int, float, tuple of widths), or a ValueError naming the
        setting, the value and what is allowed."""
        if value is None and self.nullable:
            return None
        if self.kind == "parsed" and self.parse is not None:
            try:
                return self.parse(value)
            except (TypeError, ValueError) as e:      # the parser's own words say what was wrong
                raise ValueError(f"invalid setting {name} = {value!r}: {e}") from None
        out = self._convert(value)
        if out is _BAD:
            raise ValueError(f"invalid setting {name} = {value!r}: it must be {self.describe()}")
        return out

    def _convert(self, v):
        if self.kind in ("int", "float"):
            try:
                if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v):
                    return _BAD
            except OverflowError:                             # an int too large for a float
                return _BAD
            if self.kind == "int":
                if not (isinstance(v, Integral) or float(v).is_integer()):
                    return _BAD
                v = int(v) if isinstance(v, Integral) else int(float(v))
            else:
                v = float(v)
            if self.low is not None and (v < self.low or (self.open_low and v == self.low)):
                return _BAD
            if self.high is not None and (v > self.high or (self.open_high and v == self.high)):
                return _BAD
            return v
        if self.kind == "bool":
            return v if isinstance(v, bool) else _BAD
        if self.kind == "str":
            return v if isinstance(v, str) and v else _BAD
        if self.kind == "choice":
            return v if any(v == o and type(v) is type(o) for o in self.options) else _BAD
        if self.kind == "kwargs":
            return dict(v) if isinstance(v, dict) and all(isinstance(k, str) and k for k in v) else _BAD
        if isinstance(v, (list, tuple)) and v and all(
                isinstance(w, Integral) and not isinstance(w, bool) and int(w) >= 1 for w in v):
            return tuple(int(w) for w in v)
        return _BAD


_BAD = object()


def integer(low=None, high=None, nullable=False) -> Valid:
    return Valid("int", low, high, nullable=nullable)


def number(low=None, high=None, *, above=None, below=None, nullable=False) -> Valid:
    """A finite number; ``low``/``high`` are inclusive bounds, ``above``/``below`` exclusive ones."""
    return Valid("float", low if above is None else above, high if below is None else below,
                 open_low=above is not None, open_high=below is not None, nullable=nullable)


def choice(*options, nullable=False) -> Valid:
    return Valid("choice", options=options, nullable=nullable)


FLAG, TEXT, WIDTHS = Valid("bool"), Valid("str"), Valid("widths")


def check_values(owner: str, values: dict, valid: dict[str, Valid]) -> dict:
    """Check a dict of settings against a VALID table: -> the values in their canonical types.
    Unknown names are an error that lists the known ones."""
    unknown = set(values) - set(valid)
    if unknown:
        raise ValueError(f"unknown {owner} settings {sorted(unknown)}; known: {sorted(valid)}")
    return {k: valid[k].check(k, v) for k, v in values.items()}
