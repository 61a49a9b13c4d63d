"""The values of SSP 1.0 files: typed parameter values, unit definitions and conversions,
connection and mapping transformations (read by :mod:`.ssp_read`)."""

from __future__ import annotations

from . import checks
from .errors import SystemDescriptionError
from .ssp_names import DIMS, SSC, _q, _tag
from .system import Linear, Mapping


def _bool(raw, where):
    if raw in ("true", "1"):
        return True
    if raw in ("false", "0"):
        return False
    raise SystemDescriptionError(f"{where}: {raw!r} is not a Boolean (true/false)")


def _parse_value(el, where, enum_items=None):
    """(type, value) of an ssv:Real/Integer/Boolean/String/Enumeration element."""
    tag, raw = _tag(el), el.get("value")
    if raw is None:
        raise SystemDescriptionError(f"{where}: value missing")
    if tag == "Real":
        return tag, checks.number(raw, where, err=SystemDescriptionError)
    if tag == "Integer":
        try:
            return tag, int(raw)
        except ValueError:
            raise SystemDescriptionError(f"{where}: {raw!r} is not a valid Integer") from None
    if tag == "Boolean":
        return tag, _bool(raw, where)
    if tag == "String":
        return tag, raw
    if tag == "Enumeration":  # by item name; the FMU's enumeration type gives the value
        return tag, raw
    raise SystemDescriptionError(f"{where}: ssv:{tag} parameters are not supported (Real, Integer, Boolean, "
                                 f"String, Enumeration)")


class Units:
    """Unit definitions (SSD ``ssc:Units``, an FMU's UnitDefinitions): name -> (exponents of
    the SI base units, factor, offset); ``value_SI = factor * value + offset``."""

    def __init__(self):
        self.table = {}

    def add_ssc(self, units_el):
        for u in units_el.iter(_q(SSC, "Unit")):
            b = u.find(_q(SSC, "BaseUnit"))
            if u.get("name") and b is not None:
                self.table[u.get("name")] = (tuple(int(b.get(d, 0)) for d in DIMS), float(b.get("factor", 1)),
                                             float(b.get("offset", 0)))

    def add_fmu(self, md):
        for u in getattr(md, "unitDefinitions", None) or ():
            b = u.baseUnit
            if b is not None and u.name not in self.table:
                self.table[u.name] = (tuple(int(getattr(b, d, 0) or 0) for d in DIMS), float(b.factor or 1),
                                      float(b.offset or 0))

    def conversion(self, src: str, dst: str, where: str) -> Linear | None:
        if not src or not dst or src == dst or src not in self.table or dst not in self.table:
            return None
        (d1, f1, o1), (d2, f2, o2) = self.table[src], self.table[dst]
        if d1 != d2:
            raise SystemDescriptionError(f"{where}: unit {src!r} cannot be converted to {dst!r} "
                                         f"(different dimensions)")
        lin = Linear(f1 / f2, (o1 - o2) / f2)
        return None if lin == Linear() else lin


def _transform(el, where):
    """The ssc transformation child of ``el`` (connection or mapping entry), or None."""
    for child in el:
        tag = _tag(child)
        if tag == "LinearTransformation":
            return Linear(checks.number(child.get("factor", "1"), f"{where} factor", err=SystemDescriptionError),
                          checks.number(child.get("offset", "0"), f"{where} offset", err=SystemDescriptionError))
        if tag in ("BooleanMappingTransformation", "IntegerMappingTransformation",
                   "EnumerationMappingTransformation"):
            kind = tag.removesuffix("MappingTransformation")
            conv = {"Boolean": lambda r: _bool(r, where), "Integer": int, "Enumeration": str}[kind]
            try:
                table = tuple((conv(e.get("source")), conv(e.get("target"))) for e in child.iter(_q(SSC, "MapEntry")))
            except (TypeError, ValueError):
                raise SystemDescriptionError(f"{where}: malformed ssc:{tag}") from None
            return Mapping(table)
    return None


def _compose(first, second):
    if first is None:
        return second
    if second is None:
        return first
    if isinstance(first, Linear) and isinstance(second, Linear):
        return Linear(second.factor * first.factor, second.factor * first.offset + second.offset)
    raise SystemDescriptionError("a mapping transformation and a unit conversion on one connection")
