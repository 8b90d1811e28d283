"""Building heights from OSM tags, following the Simple 3D Buildings conventions.

Order of precedence for the top of a building (or ``building:part``):

1. ``height``, else ``building:height`` (metres unless a unit is given: ``"20"``,
   ``"20 m"``, ``"65'"``, ``"12.5ft"``, ``"10'6\\""``); source ``"height"``;
2. ``building:levels`` (+ ``roof:levels``) x :data:`LEVEL_HEIGHT_M`; source ``"levels"``;
3. :data:`DEFAULT_HEIGHT_M` (10 m, about three storeys, the typical untagged city
   building); source ``"default"``.

The bottom is ``min_height``, else ``building:min_level`` x :data:`LEVEL_HEIGHT_M`, else 0
(parts that float: bridges between towers, cantilevers, canopies).

Real data is messy: a value that is not a plain number (``"approx 20m"``, ``"12,5"``,
``"28;1"``) is *repaired* when a number with an optional unit can be read out of it, else
it is ignored and the next rule applies; both are counted by the caller from the
:class:`HeightInfo` flags, never a crash.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

LEVEL_HEIGHT_M = 3.0
DEFAULT_HEIGHT_M = 10.0
MIN_EXTENT_M = 1.0  # a part whose top is not above its bottom is given this thickness
MAX_HEIGHT_M = 1000.0  # taller than any building: a typo (e.g. centimetres) is ignored

FEET_M = 0.3048
INCH_M = 0.0254
_PLAIN = re.compile(r"^\s*[+]?(\d+(?:\.\d*)?|\.\d+)\s*$")
_FEET_INCHES = re.compile(
    r"(\d+(?:\.\d+)?)\s*(?:'|ft|feet|foot)\s*(?:(\d+(?:\.\d+)?)\s*(?:\"|in))?", re.IGNORECASE)
_NUMBER_UNIT = re.compile(
    r"(?<![\w.])(\d+(?:[.,]\d+)?)\s*(km|cm|mm|m|metres?|meters?)?(?![a-z])", re.IGNORECASE)
_UNIT_M = {"km": 1000.0, "cm": 0.01, "mm": 0.001}


@dataclass(frozen=True)
class Length:
    metres: float
    repaired: bool  # the text was not a plain number of metres but a number could be read


def parse_length_m(text: str | None) -> Length | None:
    """A length tag in metres, or None when no positive length can be read from it."""
    if text is None:
        return None
    value = _read_length_m(str(text))
    if value is None:
        return None
    metres, repaired = value
    if not 0.0 < metres <= MAX_HEIGHT_M:
        return None
    return Length(metres, repaired)


def _read_length_m(text: str) -> tuple[float, bool] | None:
    if text.strip().startswith("-"):
        return None
    if _PLAIN.match(text):
        return float(text), False
    feet = _FEET_INCHES.search(text)
    if feet:
        inches = float(feet.group(2)) if feet.group(2) else 0.0
        # feet are a documented unit in OSM, so converting them is not a repair
        clean = re.fullmatch(r"\s*[\d.]+\s*(?:'|ft)\s*(?:[\d.]+\s*\")?\s*", text) is not None
        return float(feet.group(1)) * FEET_M + inches * INCH_M, not clean
    match = _NUMBER_UNIT.search(text)
    if not match:
        return None
    number = float(match.group(1).replace(",", "."))
    unit = (match.group(2) or "m").lower()
    clean = re.fullmatch(r"\s*\d+(?:\.\d+)?\s*m\s*", text) is not None  # "20 m" is valid OSM
    return number * _UNIT_M.get(unit, 1.0), not clean


def parse_levels(text: str | None) -> tuple[float, bool] | None:
    """A level count (``"12"``, ``"12.5"``; ``"28;1"`` and ``"about 5"`` are repaired to
    the first number), or None."""
    if text is None:
        return None
    if _PLAIN.match(text):
        return (float(text), False) if float(text) >= 0 else None
    match = re.search(r"\d+(?:\.\d+)?", text)
    return (float(match.group(0)), True) if match else None


@dataclass(frozen=True)
class HeightInfo:
    height_m: float
    min_height_m: float
    source: str  # "height", "levels" or "default"
    repaired: int  # tag values that were repaired (read out of non-numeric text)
    ignored: int  # tag values present but unreadable, so a later rule was used


def building_height(tags: Mapping[str, str]) -> HeightInfo:
    """Top, bottom and the source of the top of one building or part from its tags."""
    repaired = ignored = 0

    def length(key: str) -> float | None:
        nonlocal repaired, ignored
        if key not in tags:
            return None
        value = parse_length_m(tags[key])
        if value is None:
            ignored += 1
            return None
        repaired += value.repaired
        return value.metres

    def levels(key: str) -> float | None:
        nonlocal repaired, ignored
        if key not in tags:
            return None
        value = parse_levels(tags[key])
        if value is None:
            ignored += 1
            return None
        repaired += value[1]
        return value[0]

    top, source = length("height"), "height"
    if top is None:
        top = length("building:height")
    if top is None:
        n_levels, roof_levels = levels("building:levels"), levels("roof:levels")
        if n_levels is not None and n_levels + (roof_levels or 0.0) > 0:
            top, source = (n_levels + (roof_levels or 0.0)) * LEVEL_HEIGHT_M, "levels"
    bottom = length("min_height")
    if bottom is None:
        min_level = levels("building:min_level")
        bottom = min_level * LEVEL_HEIGHT_M if min_level else 0.0
    if top is None:
        # a raised part with no height of its own still gets the default thickness
        top, source = bottom + DEFAULT_HEIGHT_M if bottom else DEFAULT_HEIGHT_M, "default"
    if top <= bottom:
        repaired += 1
        top = bottom + MIN_EXTENT_M
    return HeightInfo(float(top), float(bottom), source, repaired, ignored)
