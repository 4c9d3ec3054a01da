"""The sentence table (`sentences.toml`) turned into typed, frozen views, in both directions.

- `interpret(sentence)` gives the typed view of a known sentence (a frozen dataclass named e.g. `CACST_v6`),
  or None for an unknown one (unknown but well-formed is not an error);
- `build(name, **values)` makes a `Sentence` from typed values (what the modem emulator writes);
- `decode_clock_mode(value, encoding)` reads a TOA/clock mode in the old enum or the newer bit field.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any

from ..errors import FieldError
from .sentence import Sentence, format_sentence

__all__ = ["FieldSpec", "Layout", "SentenceSpec", "TABLE", "interpret", "build", "decode_clock_mode", "ClockStatus", "spec_for"]

UTC = dt.timezone.utc


@dataclass(frozen=True)
class FieldSpec:
    name: str
    type: str
    unit: str = ""
    optional: bool = False
    decimals: int | None = None
    width: int | None = None
    values: tuple[str, ...] = ()
    description: str = ""
    min: float | None = None
    max: float | None = None


@dataclass(frozen=True)
class Layout:
    version: int | None
    fields: tuple[FieldSpec, ...]
    min_fields: int
    view: type


@dataclass(frozen=True)
class SentenceSpec:
    name: str
    direction: str
    description: str
    layouts: dict  # version (None for unversioned) -> Layout
    version_rule: str | None

    def layout_for(self, fields: tuple[str, ...], line: str = "") -> Layout:
        if self.version_rule is None:
            return self.layouts[None]
        first = fields[0].strip() if fields else ""
        try:
            number = int(first)
        except ValueError:
            raise FieldError(f"{self.name}: first field {first!r} does not select a layout version", line, self.name, "version", first) from None
        if self.version_rule == "absent_if_first_at_least_19700000":
            version = 0 if number >= 19700000 else number
        elif self.version_rule == "absent_if_first_below_6":
            version = 0 if number < 6 else number
        else:
            raise ValueError(f"unknown version rule {self.version_rule}")
        known = sorted(v for v in self.layouts if v <= version)
        if not known:
            raise FieldError(f"{self.name}: unknown layout version {version}", line, self.name, "version", first)
        # A newer firmware version than the table knows: read it with the newest older layout.
        return self.layouts[known[-1]]


_TYPES = {"int", "float", "str", "hex", "hexint", "hhmmss", "date", "timestamp", "iso8601", "clock_mode"}


def _field_spec(raw: dict, where: str) -> FieldSpec:
    if raw.get("type") not in _TYPES:
        raise ValueError(f"sentences.toml {where}: unknown field type {raw.get('type')!r}")
    return FieldSpec(
        name=raw["name"], type=raw["type"], unit=raw.get("unit", ""), optional=bool(raw.get("optional", False)),
        decimals=raw.get("decimals"), width=raw.get("width"), values=tuple(raw.get("values", ())),
        description=raw.get("description", ""), min=raw.get("min"), max=raw.get("max"),
    )


def _view_class(name: str, version: int | None, fields: tuple[FieldSpec, ...]) -> type:
    suffix = f"_v{version}" if version is not None else ""
    spec = [(f.name, Any) for f in fields] + [
        ("sentence_name", str, dataclasses.field(default=name)),
        ("layout_version", Any, dataclasses.field(default=version)),
        ("extra_fields", tuple, dataclasses.field(default=())),
    ]
    return dataclasses.make_dataclass(name + suffix, spec, frozen=True)


def _load_table() -> dict[str, SentenceSpec]:
    raw = tomllib.loads(resources.files(__package__).joinpath("sentences.toml").read_text())["sentence"]
    specs: dict[str, SentenceSpec] = {}

    def layouts_of(name: str) -> dict:
        entry = raw[name]
        if "same_as" in entry:
            return layouts_of(entry["same_as"])
        if "versions" in entry:
            built: dict = {}
            for key in sorted(entry["versions"], key=int):
                version_entry = entry["versions"][key]
                if "extends" in version_entry:
                    base = built[int(version_entry["extends"])][0]
                    fields = base + tuple(_field_spec(f, f"{name} v{key}") for f in version_entry["append"])
                else:
                    fields = tuple(_field_spec(f, f"{name} v{key}") for f in version_entry["fields"])
                built[int(key)] = (fields, version_entry.get("min_fields", len(fields)))
            return built
        fields = tuple(_field_spec(f, name) for f in entry["fields"])
        return {None: (fields, entry.get("min_fields", len(fields)))}

    for name, entry in raw.items():
        layouts = {
            version: Layout(version, fields, min_fields, _view_class(name, version, fields))
            for version, (fields, min_fields) in layouts_of(name).items()
        }
        specs[name] = SentenceSpec(name, entry["direction"], entry.get("description", ""), layouts, raw[entry.get("same_as", name)].get("version_rule"))
    return specs


TABLE: dict[str, SentenceSpec] = _load_table()


def spec_for(address: str) -> SentenceSpec | None:
    return TABLE.get(address)


_HHMMSS = re.compile(r"^(\d{2})(\d{2})(\d{2})(?:\.(\d+))?$")
_TIMESTAMP = re.compile(r"^(\d{4})(\d{2})(\d{2})(\d{2})(\d{2})(\d{2})(?:\.(\d+))?$")
_ISO = re.compile(r"^(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2}):(\d{2})(?:\.(\d+))?Z?$")


def _microseconds(fraction: str | None) -> int:
    if not fraction:
        return 0
    return int(round(int(fraction) * 10 ** (6 - len(fraction)))) if len(fraction) <= 6 else int(round(int(fraction[:7]) / 10))


def _from_text(spec: FieldSpec, text: str):
    kind = spec.type
    if kind in ("int", "clock_mode"):
        return int(text)
    if kind == "float":
        value = float(text)
        if value != value or value in (float("inf"), float("-inf")):
            raise ValueError("not a finite number")
        return value
    if kind == "str":
        if spec.values and text not in spec.values:
            raise ValueError(f"expected one of {', '.join(spec.values)}")
        return text
    if kind == "hex":
        return bytes.fromhex(text)
    if kind == "hexint":
        return int(text, 16)
    if kind == "hhmmss":
        m = _HHMMSS.match(text)
        if not m:
            raise ValueError("expected hhmmss[.fff]")
        micro = _microseconds(m.group(4))
        return dt.time(int(m.group(1)), int(m.group(2)), int(m.group(3))) if micro >= 1_000_000 else dt.time(
            int(m.group(1)), int(m.group(2)), int(m.group(3)), micro)
    if kind == "date":
        if not re.fullmatch(r"\d{8}", text):
            raise ValueError("expected YYYYMMDD")
        return dt.date(int(text[:4]), int(text[4:6]), int(text[6:]))
    if kind in ("timestamp", "iso8601"):
        m = (_TIMESTAMP if kind == "timestamp" else _ISO).match(text)
        if not m:
            raise ValueError("expected yyyyMMddHHmmss.ffffff" if kind == "timestamp" else "expected YYYY-MM-DDTHH:MM:SSZ")
        parts = [int(g) for g in m.groups()[:6]]
        return dt.datetime(*parts, _microseconds(m.group(7)), tzinfo=UTC)
    raise ValueError(f"unknown type {kind}")


def _checked(spec: FieldSpec, value):
    if spec.min is not None and value < spec.min or spec.max is not None and value > spec.max:
        raise ValueError(f"outside {spec.min}..{spec.max}")
    return value


def interpret(sentence: Sentence, line: str = ""):
    """The typed view of a known sentence, or None if the table does not know its address."""
    spec = TABLE.get(sentence.address)
    if spec is None:
        return None
    layout = spec.layout_for(sentence.fields, line)
    fields = sentence.fields
    if len(fields) < layout.min_fields:
        raise FieldError(f"{spec.name}: expected at least {layout.min_fields} fields, got {len(fields)}", line, spec.name)
    values = {}
    for index, field in enumerate(layout.fields):
        text = fields[index].strip() if index < len(fields) else ""
        if text == "":
            if field.optional or index >= len(fields):
                values[field.name] = None
                continue
            raise FieldError(f"{spec.name}.{field.name}: required field is empty", line, spec.name, field.name, text)
        try:
            values[field.name] = _checked(field, _from_text(field, text))
        except ValueError as exc:
            raise FieldError(f"{spec.name}.{field.name}: {text!r} is not a valid {field.type} ({exc})", line, spec.name, field.name, text) from None
    extra = tuple(fields[len(layout.fields):])
    return layout.view(**values, extra_fields=extra)


def _to_text(spec: FieldSpec, value) -> str:
    kind = spec.type
    if value is None:
        if not spec.optional:
            raise FieldError(f"field {spec.name} is required", field=spec.name)
        return ""
    try:
        _checked(spec, value)
    except ValueError as exc:
        raise FieldError(f"field {spec.name}: {value!r} is {exc}", field=spec.name, raw=str(value)) from None
    if kind in ("int", "clock_mode"):
        return str(int(value))
    if kind == "float":
        return f"{value:.{spec.decimals}f}" if spec.decimals is not None else repr(float(value))
    if kind == "str":
        if spec.values and value not in spec.values:
            raise FieldError(f"field {spec.name}: {value!r} is not one of {spec.values}", field=spec.name, raw=str(value))
        return str(value)
    if kind == "hex":
        return bytes(value).hex()
    if kind == "hexint":
        return f"{int(value):0{spec.width or 1}x}"
    decimals = spec.decimals if spec.decimals is not None else 0
    if kind == "hhmmss":
        return value.strftime("%H%M%S") + _fraction(value.microsecond, decimals)
    if kind == "date":
        return value.strftime("%Y%m%d")
    if kind == "timestamp":
        return value.strftime("%Y%m%d%H%M%S") + _fraction(value.microsecond, decimals)
    if kind == "iso8601":
        return value.strftime("%Y-%m-%dT%H:%M:%S") + _fraction(value.microsecond, spec.decimals or 0) + "Z"
    raise FieldError(f"unknown type {kind}")


def _fraction(microsecond: int, decimals: int) -> str:
    if decimals <= 0:
        return ""
    return "." + f"{microsecond:06d}"[:decimals]


def build(name: str, version: int | None = None, checksum_kind: str = "xor", /, **values) -> Sentence:
    """A sentence of the table from typed values; unknown names and missing required values raise FieldError.
    The first three parameters are positional-only, so a field may itself be called `name`."""
    spec = TABLE.get(name)
    if spec is None:
        raise FieldError(f"no sentence {name!r} in the table", sentence=name)
    if spec.version_rule is None:
        layout = spec.layouts[None]
    else:
        key = 0 if version in (None, 0) else version
        if key not in spec.layouts:
            raise FieldError(f"{name}: no layout for version {version}", sentence=name)
        layout = spec.layouts[key]
        if key and "version" in {f.name for f in layout.fields}:
            values.setdefault("version", key)
    unknown = set(values) - {f.name for f in layout.fields}
    if unknown:
        raise FieldError(f"{name}: unknown field(s) {sorted(unknown)}", sentence=name)
    texts = tuple(_to_text(f, values.get(f.name)) for f in layout.fields)
    sentence = Sentence(name[:2], name[2:], texts, checksum_kind)
    format_sentence(sentence)  # validates the characters
    return sentence


@dataclass(frozen=True)
class ClockStatus:
    """A TOA / clock mode read in one encoding. Sources are None where the encoding does not say."""

    raw: int
    encoding: str  # "enum" (MM1, early MM2: 0-3) or "bitfield" (MM2 fw >= 2.0.26038)
    pps_synced: bool
    clock_good: bool
    rtc_source: str | None
    pps_source: str | None


_RTC_SOURCES = ("NONE", "RTC", "USER_CMD", "GPS")
_PPS_SOURCES = ("NONE", "RTC", "CAL", "EXT", "EXT_SYNC")


def decode_clock_mode(value: int, encoding: str = "bitfield") -> ClockStatus:
    """Read a clock/TOA mode. Enum: 0 no PPS, clock bad; 1 no PPS, clock good; 2 PPS, bad; 3 PPS, good.
    Bit field: bits 0-1 RTC source (NONE, RTC, USER_CMD, GPS), bits 2-4 PPS source (NONE, RTC, CAL, EXT, EXT_SYNC);
    synced means an external PPS (EXT or EXT_SYNC, which UG p.89 counts as valid for synchronous transmissions)."""
    value = int(value)
    if encoding == "enum":
        if not 0 <= value <= 3:
            raise FieldError(f"clock mode {value} is not an enum value 0-3", field="clock_mode", raw=str(value))
        return ClockStatus(value, "enum", value >= 2, value in (1, 3), None, None)
    if encoding == "bitfield":
        rtc, pps = value & 0b11, (value >> 2) & 0b111
        if value < 0 or value > 0b11111 or pps >= len(_PPS_SOURCES):
            raise FieldError(f"clock mode {value} is not a valid bit field", field="clock_mode", raw=str(value))
        return ClockStatus(value, "bitfield", _PPS_SOURCES[pps] in ("EXT", "EXT_SYNC"), _RTC_SOURCES[rtc] in ("USER_CMD", "GPS"),
                           _RTC_SOURCES[rtc], _PPS_SOURCES[pps])
    raise ValueError(f"encoding must be 'enum' or 'bitfield', got {encoding!r}")
