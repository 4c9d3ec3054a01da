"""The sentence table (`sentences.toml`) turned into typed, frozen views, in both directions.

- `interpret(sentence)` gives the typed view of a known sentence (a frozen dataclass named e.g. `CACST_v6`),
  or None for an address the table does not know (`parse_typed` wraps those in `UnknownSentence`);
- `build(name, **values)` makes a `Sentence` from typed values (what the modem emulator writes);
- `decode_clock_mode(value, encoding)` reads a TOA/clock mode in the old enum or the newer bit field.

Field counts are checked against every layout the table knows for the sentence and its version, the maximum as
well as the minimum: a record whose count no layout has raises `FieldCountError`, because its values could only
be read shifted (a v0 `$CACST` with two fields fused into one has 28 fields, and no v0 layout has 28). A record
from a firmware version newer than the table is read with the newest older layout and marked `anomaly`.

One count past the layout is tolerated: a single empty field after the last one (`$CACYC,0,1,2,2,1,0,*77`, from a
real modem log). It cannot shift a value, since every field is where the layout puts it and the extra one holds
nothing, so refusing it would only lose a good record; the view says so in `anomaly` and in `quirks`
(`TRAILING_EMPTY_FIELD`), for the session to count. Two empty fields, or a non-empty one, stay `FieldCountError`s.

A `sentence` field (the logged sentence of `$CARBR`, the relayed command of `$CAACM`) is read as a
`NestedSentence`: its text, and its own typed view where the table can read it. An inner sentence that is unknown
keeps its raw fields (`UnknownSentence`); one that is malformed keeps its text and the error, and the outer view's
`anomaly` says so: a log retrieval must not lose the record of a line the modem once wrote badly, and nothing an
inner sentence holds can raise out of reading the outer one.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from importlib import resources

from ..errors import FieldCountError, FieldError, NestingTooDeepError, NmeaError, TableError
from . import fieldtypes
from .fieldtypes import TAIL_TYPES, TYPES
from .sentence import Checksum, Sentence, format_sentence, parse
from .views import NestedSentence, UnknownSentence, view_class

__all__ = ["FieldSpec", "Layout", "SentenceSpec", "TABLE", "interpret", "build", "decode_clock_mode", "ClockStatus", "spec_for",
           "TRAILING_EMPTY_FIELD"]

# The quirk code of a record with one empty field past its layout (see the module docstring).
TRAILING_EMPTY_FIELD = "trailing_empty_field"
# How deep sentences nested in sentences are typed (a $CARBR logging a $CAACM relaying a command is 2); deeper
# ones keep their text. The bound keeps a crafted line from recursing to Python's limit.
MAX_NESTING = 4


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
    counts: frozenset  # the field counts a record of this layout may have (a tail field: the least count)
    view: type

    @property
    def tail(self) -> bool:
        """Whether the last field takes the rest of the sentence (free text, a nested sentence)."""
        return bool(self.fields) and self.fields[-1].type in TAIL_TYPES

    @property
    def min_fields(self) -> int:
        return min(self.counts)

    def accepts(self, count: int) -> bool:
        return count >= self.min_fields if self.tail else count in self.counts


def _first_number(spec: "SentenceSpec", fields: tuple[str, ...], line: str) -> int:
    first = fields[0].strip() if fields else ""
    try:
        return fieldtypes.parse_int(first)
    except ValueError:
        raise FieldError(f"{spec.name}: first field {first!r} does not select a layout version", line, spec.name, "version", first) from None


# How the fields select a layout: each rule gives the layout version the record claims.
def _absent_if_first_at_least_19700000(spec, fields, line):  # $CAXST v0 starts with the date (GOBY)
    number = _first_number(spec, fields, line)
    return 0 if number >= 19700000 else number


def _absent_if_first_below_6(spec, fields, line):  # $CACST v0 starts with the mode, 0-2 (UG Table 9)
    number = _first_number(spec, fields, line)
    return 0 if number < 6 else number


def _append_crlf_present(spec, fields, line):  # $CAPST: field 5 is append_CRLF (0/1) from 2.0.18841 on (UG p.21)
    return 1 if len(fields) >= 7 and fields[4].strip() in ("0", "1") else 0


def _type_first(spec, fields, line):  # $CACMA: firmware 3.0.0 moved the type (PNG) before the time (PYA3 ping.py)
    return 2 if fields and _ISO_START.match(fields[0]) else 3


_ISO_START = re.compile(r"\d{4}-\d{2}-\d{2}T")


VERSION_RULES = {
    "absent_if_first_at_least_19700000": _absent_if_first_at_least_19700000,
    "absent_if_first_below_6": _absent_if_first_below_6,
    "append_crlf_present": _append_crlf_present,
    "type_first": _type_first,
}


@dataclass(frozen=True)
class SentenceSpec:
    name: str
    direction: str
    description: str
    layouts: dict  # version (None for unversioned) -> Layout
    version_rule: str | None

    def claimed_version(self, fields: tuple[str, ...], line: str = "") -> int | None:
        return None if self.version_rule is None else VERSION_RULES[self.version_rule](self, fields, line)

    def layout_for(self, fields: tuple[str, ...], line: str = "") -> Layout:
        """The layout to read a record with: its version's, or for a version newer than the table knows, the
        newest older one."""
        version = self.claimed_version(fields, line)
        if version is None:
            return self.layouts[None]
        known = sorted(v for v in self.layouts if v <= version)
        if not known:
            raise FieldError(f"{self.name}: unknown layout version {version}", line, self.name, "version", str(version))
        return self.layouts[known[-1]]


def _field_spec(raw: dict, where: str) -> FieldSpec:
    if raw.get("type") not in TYPES:
        raise TableError(f"sentences.toml {where}: unknown field type {raw.get('type')!r}")
    if "name" not in raw:
        raise TableError(f"sentences.toml {where}: a field needs a name")
    return FieldSpec(
        name=raw["name"], type=raw["type"], unit=raw.get("unit", ""), optional=bool(raw.get("optional", False)),
        decimals=raw.get("decimals"), width=raw.get("width"), values=tuple(raw.get("values", ())),
        description=raw.get("description", ""), min=raw.get("min"), max=raw.get("max"),
    )


def _layout_entries(raw: dict, name: str, seen: tuple[str, ...] = ()) -> dict:
    """version -> (fields, counts) for one sentence, following `same_as` and `extends`."""
    if name not in raw:
        raise TableError(f"sentences.toml: {seen[-1] if seen else name} refers to unknown sentence {name!r}")
    if name in seen:
        raise TableError(f"sentences.toml: `same_as` loop through {name}")
    entry = raw[name]
    if "same_as" in entry:
        return _layout_entries(raw, entry["same_as"], seen + (name,))
    if "versions" not in entry:
        fields = tuple(_field_spec(f, name) for f in entry.get("fields", ()))
        return {None: (fields, _counts(entry, fields, name))}
    built: dict = {}
    for key in sorted(entry["versions"], key=int):
        version_entry = entry["versions"][key]
        where = f"{name} v{key}"
        if "extends" in version_entry:
            base = int(version_entry["extends"])
            if base not in built:
                raise TableError(f"sentences.toml {where}: extends unknown version {base}")
            fields = built[base][0] + tuple(_field_spec(f, where) for f in version_entry["append"])
        else:
            fields = tuple(_field_spec(f, where) for f in version_entry["fields"])
        built[int(key)] = (fields, _counts(version_entry, fields, where))
    return built


def _counts(entry: dict, fields: tuple[FieldSpec, ...], where: str) -> frozenset:
    tails = [i for i, f in enumerate(fields) if f.type in TAIL_TYPES]
    if tails and tails != [len(fields) - 1]:
        raise TableError(f"sentences.toml {where}: only the last field may take the rest of the sentence")
    counts = frozenset(entry.get("counts", (len(fields),)))
    if not counts or any(not isinstance(c, int) or c < 0 or c > len(fields) for c in counts):
        raise TableError(f"sentences.toml {where}: counts {sorted(counts)} must lie in 0..{len(fields)}")
    return counts


def _load_table() -> dict[str, SentenceSpec]:
    try:
        raw = tomllib.loads(resources.files(__package__).joinpath("sentences.toml").read_text())["sentence"]
    except (tomllib.TOMLDecodeError, KeyError) as exc:
        raise TableError(f"sentences.toml cannot be read: {exc}") from None
    specs: dict[str, SentenceSpec] = {}
    for name, entry in raw.items():
        if entry.get("direction") not in ("host", "modem"):
            raise TableError(f"sentences.toml {name}: direction must be 'host' or 'modem'")
        root = entry.get("same_as", name)
        rule = raw.get(root, {}).get("version_rule")
        if rule is not None and rule not in VERSION_RULES:
            raise TableError(f"sentences.toml {name}: unknown version rule {rule!r}")
        layouts = {
            version: Layout(version, fields, counts, view_class(name, version, tuple(f.name for f in fields)))
            for version, (fields, counts) in _layout_entries(raw, name).items()
        }
        specs[name] = SentenceSpec(name, entry["direction"], entry.get("description", ""), layouts, rule)
    return specs


TABLE: dict[str, SentenceSpec] = _load_table()


def spec_for(address: str) -> SentenceSpec | None:
    """The sentence table's layout for an address such as "CACST", or None for a sentence the table lacks."""
    return TABLE.get(address)


def _checked(spec: FieldSpec, value):
    if spec.min is not None and value < spec.min or spec.max is not None and value > spec.max:
        raise ValueError(f"outside {spec.min}..{spec.max}")
    return value


def _trailing_empty_field(layout: Layout, fields: tuple[str, ...]) -> bool:
    """Whether a record is a whole record of `layout` plus one empty field (the tolerated quirk)."""
    return (not layout.tail and len(fields) == len(layout.fields) + 1 and layout.accepts(len(layout.fields))
            and fields[-1] == "")


def _count_error(spec: SentenceSpec, layout: Layout, fields: tuple[str, ...], line: str) -> FieldCountError:
    count = len(fields)
    label = spec.name if layout.version is None else f"{spec.name} v{layout.version}"
    if layout.tail:
        expected, wanted = (layout.min_fields,), f"at least {layout.min_fields}"
    else:
        expected = tuple(sorted(layout.counts))
        wanted = " or ".join(str(c) for c in expected)
    message = f"{label}: {count} fields, but its layouts have {wanted}"
    past = count - len(layout.fields)
    if not layout.tail and past > 0:
        # Say why the one tolerated excess (a single trailing empty field) does not apply.
        if past > 1:
            message += f" ({past} fields past the layout; only a single trailing empty one is tolerated)"
        else:
            message += f" (field {count} past the layout is {fields[-1]!r}, not empty)"
    return FieldCountError(message, line, spec.name, count, expected)


def interpret(sentence: Sentence, line: str = ""):
    """The typed view of a known sentence, or None if the table does not know its address.

    Raises `FieldCountError` for a field count that no layout of the record's version has (but one trailing empty
    field past the layout is read, as a quirk: see the module docstring), and `FieldError` for a value its field's
    type does not accept. A nested sentence never raises: its problems are kept in its `NestedSentence`."""
    return _interpret(sentence, line, 0)


def _nested(text: str, depth: int) -> NestedSentence:
    """A sentence nested `depth` deep, typed where the table can read it; its problems are kept, never raised."""
    try:
        sentence = parse("$" + text, Checksum.ALLOW_MISSING)  # the same checks as a line: address, talker, characters
    except NmeaError as exc:
        return NestedSentence(text, None, None, exc)
    if depth > MAX_NESTING:
        error = NestingTooDeepError(f"a sentence nested {depth} deep (more than {MAX_NESTING}) is kept as text", text,
                                    depth, MAX_NESTING)
        return NestedSentence(text, sentence, None, error)
    try:
        typed = _interpret(sentence, text, depth)
    except NmeaError as exc:
        return NestedSentence(text, sentence, None, exc)
    return NestedSentence(text, sentence, UnknownSentence.of(sentence) if typed is None else typed)


def _interpret(sentence: Sentence, line: str, depth: int):
    spec = TABLE.get(sentence.address)
    if spec is None:
        return None
    fields = sentence.fields
    layout = spec.layout_for(fields, line)
    claimed = spec.claimed_version(fields, line)
    newer = claimed is not None and claimed not in spec.layouts
    count = len(fields)
    extra: tuple[str, ...] = ()
    quirks: tuple[str, ...] = ()
    anomaly = None
    if not layout.accepts(count):
        if newer and count > len(layout.fields):
            extra = tuple(fields[len(layout.fields):])
        elif _trailing_empty_field(layout, fields):
            quirks = (TRAILING_EMPTY_FIELD,)
            anomaly = f"field {count} is empty and past the {len(layout.fields)}-field layout (a firmware quirk): ignored"
        else:
            raise _count_error(spec, layout, fields, line)
    if newer:
        anomaly = (f"layout version {claimed} is not in the table: read with the v{layout.version} layout"
                   + (f", {len(extra)} trailing field(s) kept in extra_fields" if extra else ""))
    untyped: list[str] = []  # nested sentences that could not be typed
    values = {}
    for index, field in enumerate(layout.fields):
        raw = (",".join(fields[index:]) if field.type in TAIL_TYPES else fields[index]) if index < count else ""
        # Text keeps no surrounding spaces; numbers, hex and times must have none (no firmware writes them).
        text = raw.strip() if field.type in fieldtypes.TEXT_TYPES else raw
        if text.strip() == "":
            if field.optional or index >= count:
                values[field.name] = None
                continue
            raise FieldError(f"{spec.name}.{field.name}: required field is empty", line, spec.name, field.name, text)
        if field.type == "sentence":
            nested = values[field.name] = _nested(text, depth + 1)
            if nested.error is not None:
                untyped.append(f"{field.name}: the nested sentence is kept as text ({nested.error.reason})")
            continue
        try:
            values[field.name] = _checked(field, fieldtypes.from_text(field.type, text, field.values))
        except ValueError as exc:
            raise FieldError(f"{spec.name}.{field.name}: {text!r} is not a valid {field.type} ({exc})", line, spec.name, field.name, text) from None
    if untyped:
        anomaly = "; ".join(([anomaly] if anomaly else []) + untyped)
    return layout.view(**values, extra_fields=extra, anomaly=anomaly, quirks=quirks)


def _to_text(spec: FieldSpec, value) -> str:
    if value is None:
        if not spec.optional:
            raise FieldError(f"field {spec.name} is required", field=spec.name)
        return ""
    try:
        _checked(spec, value)
    except (ValueError, TypeError) as exc:
        raise FieldError(f"field {spec.name}: {value!r} is {exc}", field=spec.name, raw=str(value)) from None
    if spec.values and value not in spec.values:
        raise FieldError(f"field {spec.name}: {value!r} is not one of {spec.values}", field=spec.name, raw=str(value))
    try:
        return fieldtypes.to_text(spec.type, value, spec.decimals, spec.width)
    except (ValueError, TypeError, AttributeError) as exc:
        raise FieldError(f"field {spec.name}: {value!r} cannot be written as {spec.type} ({exc})", field=spec.name, raw=str(value)) from None


def build(name: str, version: int | None = None, checksum_kind: str = "xor", /, **values) -> Sentence:
    """A sentence of the table from typed values; unknown names and missing required values raise FieldError.
    The first three parameters are positional-only, so a field may itself be called `name`. A tail field's text
    (free text, a nested sentence) may hold commas: it becomes as many fields."""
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
    texts = [_to_text(f, values.get(f.name)) for f in layout.fields]
    if layout.tail:
        texts = texts[:-1] + texts[-1].split(",")
    sentence = Sentence(name[:2], name[2:], tuple(texts), checksum_kind)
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
    if isinstance(value, bool) or not isinstance(value, int):
        raise FieldError(f"clock mode must be an integer, got {value!r}", field="clock_mode", raw=str(value))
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
    raise FieldError(f"encoding must be 'enum' or 'bitfield', got {encoding!r}", field="clock_mode")
