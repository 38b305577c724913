"""Selection rules as data (seed Section VI): which scored candidates form the grasp set.

A rule is a short string plus a size::

    {"rule": "DcU|DbU>=0.9", "top_n": 30}

reads "among the candidates with DbU ≥ 0.9, the top 30 by DcU" — the seed's "DcU+DbU" set. The grammar is::

    rule    := order ("|" filter)*
    order   := key ("," key)*              # sort keys, the first one most significant
    key     := MEASURE [":asc" | ":desc"]  # default: the rule's ``order`` (descending unless told)
    filter  := MEASURE OP NUMBER           # OP one of >=  >  <=  <
    MEASURE := a column of the score rows, case-insensitive (sa, sau, da, dau, db, dbu, dc, dcu, dbu_se, …)

Filters are ANDed. A candidate whose value of any used measure is missing, None or NaN is left out. Ties keep the
candidates' original order, so a rule on the same table always selects the same rows.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .errors import InvalidSettings

#: The seed's names for its grasp-set rules (Section VI, footnote 10: more than 90 % simulated success).
PRESETS: dict[str, str] = {"dcu+dbu": "DcU|DbU>=0.9"}

_MEASURE = r"[A-Za-z_][A-Za-z0-9_]*"
_KEY_RE = re.compile(rf"^\s*({_MEASURE})\s*(?::\s*(asc|desc))?\s*$", re.IGNORECASE)
_FILTER_RE = re.compile(rf"^\s*({_MEASURE})\s*(>=|<=|>|<)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")
_OPS = {">=": lambda a, b: a >= b, ">": lambda a, b: a > b, "<=": lambda a, b: a <= b, "<": lambda a, b: a < b}


@dataclass(frozen=True)
class SortKey:
    """One ordering key: a measure name (lower case) and its direction."""

    measure: str
    descending: bool = True


@dataclass(frozen=True)
class Filter:
    """Keep rows with ``row[measure] op threshold``."""

    measure: str
    op: str
    threshold: float

    def passes(self, value: float) -> bool:
        return _OPS[self.op](value, self.threshold)


@dataclass(frozen=True)
class SelectionRule:
    """A parsed selection rule; :meth:`apply` picks row indices, best first."""

    keys: tuple[SortKey, ...]
    filters: tuple[Filter, ...] = ()
    top_n: int | None = None
    text: str = ""

    @classmethod
    def parse(cls, text: str, top_n: int | None = None, order: str = "desc") -> SelectionRule:
        """Parse ``text`` (see the module docstring). ``order`` ("asc"/"desc") is the default key direction."""
        if not isinstance(text, str) or not text.strip():
            raise InvalidSettings("selection rule is empty; expected e.g. 'DcU|DbU>=0.9'")
        if order not in ("asc", "desc"):
            raise InvalidSettings(f"selection order must be 'asc' or 'desc', got {order!r}")
        if top_n is not None and (isinstance(top_n, bool) or not isinstance(top_n, int) or top_n < 1):
            raise InvalidSettings(f"top_n must be a positive integer or None, got {top_n!r}")
        source = PRESETS.get(text.strip().lower(), text)
        parts = source.split("|")
        keys = []
        for raw in parts[0].split(","):
            m = _KEY_RE.match(raw)
            if not m:
                raise InvalidSettings(
                    f"selection rule {text!r}: cannot read sort key {raw.strip()!r}; expected a measure name "
                    "such as 'DcU' or 'DcU:asc' before the first '|'"
                )
            direction = (m.group(2) or order).lower()
            keys.append(SortKey(m.group(1).lower(), direction == "desc"))
        filters = []
        for raw in parts[1:]:
            m = _FILTER_RE.match(raw)
            if not m:
                raise InvalidSettings(
                    f"selection rule {text!r}: cannot read filter {raw.strip()!r}; expected MEASURE OP NUMBER "
                    "with OP one of >=, >, <=, < (e.g. 'DbU>=0.9')"
                )
            filters.append(Filter(m.group(1).lower(), m.group(2), float(m.group(3))))
        return cls(tuple(keys), tuple(filters), top_n, text)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> SelectionRule:
        """From ``{"rule": "...", "top_n": 30, "order": "desc"}`` (``top_n`` and ``order`` optional)."""
        if not isinstance(data, Mapping) or "rule" not in data:
            raise InvalidSettings('selection must be an object with a \'rule\' string, e.g. {"rule": "DcU|DbU>=0.9"}')
        unknown = set(data) - {"rule", "top_n", "order"}
        if unknown:
            raise InvalidSettings(f"selection has unknown fields {sorted(unknown)}; allowed: rule, top_n, order")
        return cls.parse(data["rule"], top_n=data.get("top_n"), order=data.get("order", "desc"))

    def to_json(self) -> dict:
        return {"rule": self.text, "top_n": self.top_n}

    @property
    def measures(self) -> tuple[str, ...]:
        """Every measure the rule reads (lower case), sort keys first."""
        seen: dict[str, None] = {}
        for k in self.keys:
            seen[k.measure] = None
        for f in self.filters:
            seen[f.measure] = None
        return tuple(seen)

    def apply(self, rows: Sequence[Mapping[str, Any] | Any]) -> list[int]:
        """Indices into ``rows`` of the selected candidates, best first.

        A row is a mapping from measure names (any case) to numbers, or an object with ``to_json()`` giving one
        (e.g. :class:`sim.methods.MethodScores`). Raises :class:`InvalidSettings` if a measure the rule uses
        appears in none of the rows (a typo, most likely).
        """
        table = [_lower_keys(r) for r in rows]
        if table:
            for name in self.measures:
                if not any(name in r for r in table):
                    known = sorted(set().union(*(r.keys() for r in table)))
                    raise InvalidSettings(
                        f"selection rule {self.text!r} uses {name!r}, which no candidate has; "
                        f"known measures: {', '.join(known)}"
                    )
        kept = []
        for i, r in enumerate(table):
            raw = {name: _number(r.get(name)) for name in self.measures}
            values = {name: v for name, v in raw.items() if v is not None}
            if len(values) < len(raw):
                continue
            if all(f.passes(values[f.measure]) for f in self.filters):
                kept.append((i, values))
        # Python's sort is stable, so sorting by the least significant key first gives a lexicographic order.
        for key in reversed(self.keys):
            kept.sort(key=lambda item: item[1][key.measure], reverse=key.descending)
        chosen = [i for i, _ in kept]
        return chosen if self.top_n is None else chosen[: self.top_n]


def _lower_keys(row: Mapping[str, Any] | Any) -> dict[str, Any]:
    if not isinstance(row, Mapping):
        if hasattr(row, "to_json"):
            row = row.to_json()
        else:
            raise InvalidSettings(f"cannot read scores from a {type(row).__name__}")
    return {str(k).lower(): v for k, v in row.items()}


def _number(value: Any) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(x) else x
