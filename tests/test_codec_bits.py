import math

import bitstring
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codec.bits import Authenticator, Codec, ReplayGuard, loads_schema
from codec.errors import AuthenticationError, CodecError, DecodeError, OutOfRangeError, ReplayError, SchemaError
from codec.messages import load_project_messages

SIMPLE = loads_schema("""
[[message]]
name = "Probe"
id = 30
max_bytes = 16
field = [
  { name = "depth", type = "double", label = "required", min = 0, max = 100, precision = 1 },
  { name = "count", type = "int32", label = "optional", min = -5, max = 5 },
  { name = "tag", type = "string", label = "optional", max_length = 4 },
  { name = "items", type = "uint32", label = "repeated", min = 0, max = 3, max_repeat = 3 },
]
""", "probe.toml")


def test_strict_encoding_names_message_field_value_and_bound():
    codec = Codec(SIMPLE)
    with pytest.raises(OutOfRangeError) as info:
        codec.encode("Probe", {"depth": 100.06})
    assert (info.value.message_name, info.value.field, info.value.value) == ("Probe", "depth", 100.06)
    assert "[0, 100]" in str(info.value)
    with pytest.raises(OutOfRangeError, match="max_length 4"):
        codec.encode("Probe", {"depth": 1.0, "tag": "toolong"})
    with pytest.raises(OutOfRangeError, match="max_repeat 3"):
        codec.encode("Probe", {"depth": 1.0, "items": [0, 1, 2, 3]})
    with pytest.raises(CodecError, match="required field is not set"):
        codec.encode("Probe", {})
    with pytest.raises(CodecError, match="unknown field"):
        codec.encode("Probe", {"depth": 1.0, "dpeth": 2.0})


def test_clamp_and_dccl_policies_must_be_asked_for():
    codec = Codec(SIMPLE)
    clamped = codec.decode(codec.encode("Probe", {"depth": 250.0, "count": -9, "tag": "abcdef"}, policy="clamp"), now_s=0).values
    assert clamped == {"depth": 100.0, "count": -5, "tag": "abcd", "items": []}
    dccl = codec.decode(codec.encode("Probe", {"depth": 250.0, "count": -9}, policy="dccl"), now_s=0).values
    assert dccl == {"depth": 0.0, "items": []}  # DCCL's zero code: min for required, unset for optional
    with pytest.raises(CodecError, match="policy must be one of"):
        codec.encode("Probe", {"depth": 1.0}, policy="lenient")


def test_decoding_rejects_unknown_ids_truncation_and_values_outside_the_schema():
    codec = Codec(SIMPLE)
    frame = codec.encode("Probe", {"depth": 42.5, "count": 3, "tag": "ab", "items": [1, 2]})
    with pytest.raises(DecodeError, match="unknown message id 31"):
        codec.decode(bytes([62]) + frame[1:], now_s=0)
    for cut in range(1, len(frame)):
        with pytest.raises(DecodeError, match="truncated"):
            codec.decode(frame[:cut], now_s=0)
    # depth is 10 bits for 0..1000 codes; the code 1023 decodes past max.
    bad = bytes([60, 0xFF, 0x03, 0, 0])
    with pytest.raises(DecodeError, match="outside"):
        codec.decode(bad, now_s=0)
    assert codec.decode(bad, policy="dccl", now_s=0).values["depth"] == pytest.approx(102.3)


def test_trailing_zero_padding_is_ignored_and_concatenations_split():
    codec = Codec(SIMPLE)
    a = codec.encode("Probe", {"depth": 1.0})
    b = codec.encode("Probe", {"depth": 2.0, "items": [3]})
    assert codec.decode(a + bytes(32 - len(a)), now_s=0).values["depth"] == 1.0
    with pytest.raises(DecodeError, match="non-zero bytes follow"):
        codec.decode(a + b, now_s=0)
    both = codec.decode_all(a + b + bytes(5), now_s=0)
    assert [m.values["depth"] for m in both] == [1.0, 2.0] and both[1].values["items"] == [3]


@pytest.mark.parametrize("text,message", [
    ('[[message]]\nname="A"\nid=1\nmax_bytes=2\nfield=[{name="x",type="double",label="required",min=0,max=1000,precision=2}]', "exceeds max_bytes 2"),
    ('[[message]]\nname="A"\nid=1\nfield=[{name="x",type="double",label="required",min=0,max=1,precison=2}]', "unknown key"),
    ('[[message]]\nname="A"\nid=1\nfield=[{name="x",type="double",label="required",min=0.05,max=1,resolution=0.1}]', "not a multiple"),
    ('[[message]]\nname="A"\nid=1\nfield=[{name="x",type="double",label="required",min=0,max=1,resolution=0.1,precision=1}]', "not both"),
    ('[[message]]\nname="A"\nid=1\nfield=[{name="x",type="int32",label="repeated",min=0,max=1}]', "max_repeat"),
    ('[[message]]\nname="A"\nid=1\nfield=[{name="s",type="string",label="required",max_length=4,in_head=true}]', "fixed size"),
    ('[[message]]\nname="A"\nid=40000', "0..32767"),
    ('[[message]]\nname="A"\nid=1\n[[message]]\nname="B"\nid=1', "already used"),
    ('[[message]]\nname="A"\nid=1\ncodec_version=3\nfield=[{name="x",type="bool",oneof="o"}]', "codec_version 4"),
    ('[[message]]\nname="A"\nid=1\nfield=[{name="x",type="Nope",label="required"}]', "unknown type"),
    ('[[message]]\nname="A"\nid=1\nfield=[{name="x",type="double",label="required",min=1,max=0}]', "below"),
])
def test_bad_schemas_fail_at_load_naming_file_and_key(text, message):
    with pytest.raises(SchemaError, match=message) as info:
        loads_schema(text, "bad.toml")
    # The key path names the message (and its field, where the fault is in one), and the text starts file:key.
    assert info.value.source == "bad.toml" and info.value.key.startswith("message[")
    assert str(info.value).startswith(f"bad.toml:{info.value.key}: ")


def test_project_messages_fit_one_rate0_frame_even_with_authentication():
    schemas = load_project_messages()
    expected = {"EnvironmentUpdate", "EnvironmentSelect", "EnvironmentBaseOffset", "Ack", "VehicleStatus", "BeaconPing"}
    assert expected <= set(schemas)
    codec = Codec(schemas, Authenticator(b"0123456789abcdef"))
    for name in expected:
        assert codec.size(name)[1] <= 32, name


def test_environment_update_carries_the_field_weights_at_one_millimetre_per_second():
    codec = Codec(load_project_messages())
    weights = [-6.112, 15.368, -1.441, 2.219, 0.138, -0.322, -1.994]
    # Every KDE support point of the ICEX20 set fits the bounds.
    values = {"eof_set_id": 0xF822094B, "sequence": 7, "time": 1583785320.0,
              "weights": [{"index": i + 1, "weight": w} for i, w in enumerate(weights)] + [{"index": 8, "weight": 17.667}]}
    frame = codec.encode("EnvironmentUpdate", values)
    assert len(frame) <= 28
    decoded = codec.decode(frame, now_s=1583785320.0).values
    assert [d["weight"] for d in decoded["weights"]] == pytest.approx(weights + [17.667], abs=5e-4)
    assert decoded["eof_set_id"] == 0xF822094B


def test_authentication_tag_and_replay_guard():
    schemas = load_project_messages()
    key = b"pre-shared key for ICEX"
    sender = Codec(schemas, Authenticator(key))
    receiver = Codec(schemas, Authenticator(key))
    message = {"eof_set_id": 1, "sequence": 254, "time": 3600.0}
    frame = sender.encode("EnvironmentSelect", message)
    assert len(frame) == Codec(schemas).size("EnvironmentSelect")[1] + 4
    assert receiver.decode(frame, now_s=3600.0).values["sequence"] == 254
    with pytest.raises(ReplayError, match="not after"):
        receiver.decode(frame, now_s=3600.0)
    wrapped = sender.encode("EnvironmentSelect", message | {"sequence": 1})  # 254 -> 1 is forward across the wrap
    assert receiver.decode(wrapped, now_s=3600.0).values["sequence"] == 1
    with pytest.raises(AuthenticationError):
        Codec(schemas, Authenticator(b"another key, wrong one")).decode(frame, now_s=3600.0)
    tampered = bytearray(sender.encode("EnvironmentSelect", message | {"sequence": 2}))
    tampered[3] ^= 0x10
    with pytest.raises(AuthenticationError):
        receiver.decode(bytes(tampered), now_s=3600.0)
    with pytest.raises(DecodeError, match="authentication tag"):
        receiver.decode(frame[:-2], now_s=3600.0)
    guard = ReplayGuard({("EnvironmentSelect", None): 10})
    with pytest.raises(ReplayError):
        guard.check(("EnvironmentSelect", None), 10 + 200, 256)  # far "ahead" is behind in serial arithmetic


# --- property tests over random schemas -------------------------------------------------------------------------

@st.composite
def field_specs(draw, index):
    kind = draw(st.sampled_from(["int", "uint", "double", "float", "bool", "enum", "string", "bytes"]))
    label = draw(st.sampled_from(["required", "optional", "repeated"]))
    spec = {"name": f"f{index}", "label": label}
    if label == "repeated":
        spec["max_repeat"] = draw(st.integers(1, 4))
        spec["min_repeat"] = draw(st.integers(0, spec["max_repeat"]))
    if kind in ("int", "uint"):
        low = draw(st.integers(-1000, 1000)) if kind == "int" else draw(st.integers(0, 1000))
        spec |= {"type": "int64" if kind == "int" else "uint32", "min": low, "max": low + draw(st.integers(1, 100000))}
        if draw(st.booleans()):
            spec["precision"] = draw(st.integers(1, 2))  # DCCL scales integers by 10^precision
    elif kind == "double":
        precision = draw(st.integers(-1, 4))
        low = draw(st.integers(-10**5, 10**5)) / 10 ** max(precision, 0)
        low = round(low, max(precision, 0)) if precision >= 0 else round(low, -1)
        high = low + draw(st.integers(1, 10**6)) * 10.0 ** -precision
        spec |= {"type": "double", "min": low, "max": round(high, max(precision, 0)), "precision": precision}
    elif kind == "float":  # single precision: DCCL rounds every step to float
        precision = draw(st.integers(0, 2))
        low = draw(st.integers(-1000 * 10**precision, 1000 * 10**precision)) / 10**precision
        high = round(low + draw(st.integers(2, 10**4)) * 10.0 ** -precision, precision)
        spec |= {"type": "float", "min": low, "max": high, "precision": precision}
    elif kind == "enum":
        count = draw(st.integers(1, 6))
        numbers = draw(st.lists(st.integers(-50, 50), min_size=count, max_size=count, unique=True))
        spec |= {"type": "enum", "values": {f"V{n + 50}": n for n in numbers}, "packed_enum": draw(st.booleans())}
    elif kind in ("string", "bytes"):
        spec |= {"type": kind, "max_length": draw(st.integers(1, 12))}
    else:
        spec["type"] = "bool"
    return spec


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value + '"'
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    return repr(value)


@st.composite
def schemas_and_values(draw):
    version = draw(st.sampled_from([3, 4]))
    fields = [draw(field_specs(i)) for i in range(draw(st.integers(1, 6)))]
    presence = draw(st.booleans())
    lines = ["[[message]]", 'name = "Random"', f"id = {draw(st.integers(0, 32767))}", f"codec_version = {version}"]
    if presence:
        lines.append('codec_group = "dccl.presence"')
    body = ",\n".join("  { " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in f.items()) + " }" for f in fields)
    text = "\n".join(lines) + "\nfield = [\n" + body + "\n]\n"
    message_id = int(lines[2].split("=")[1])
    values = {}
    for f in fields:
        draw_one = lambda: _value(draw, f)  # noqa: E731
        if f["label"] == "repeated":
            values[f["name"]] = [draw_one() for _ in range(draw(st.integers(f["min_repeat"], f["max_repeat"])))]
        elif f["label"] == "required" or draw(st.booleans()):
            values[f["name"]] = draw_one()
    return text, values, version, {"id": message_id, "fields": fields, "presence": presence}


def _value(draw, f):
    kind = f["type"]
    if kind in ("int64", "uint32"):
        return draw(st.integers(f["min"], f["max"]))
    if kind == "double":
        return draw(st.floats(f["min"], f["max"], allow_nan=False))
    if kind == "float":  # a step inside the bounds, so single-precision rounding cannot push it past one
        res = 10.0 ** -f["precision"]
        steps = round((f["max"] - f["min"]) / res)
        return f["min"] + (draw(st.integers(1, steps - 1)) + draw(st.floats(-0.4, 0.4))) * res
    if kind == "bool":
        return draw(st.booleans())
    if kind == "enum":
        return draw(st.sampled_from(sorted(f["values"])))
    if kind == "string":
        return draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz ", min_size=1, max_size=f["max_length"]))
    return draw(st.binary(min_size=1, max_size=f["max_length"]))


@settings(max_examples=400, deadline=None)
@given(schemas_and_values())
def test_random_schemas_round_trip(case):
    text, values, version, layout = case
    codec = Codec(loads_schema(text))
    schema = codec.schema("Random")
    frame = codec.encode("Random", values)
    low, high = codec.size("Random")
    assert low <= len(frame) <= high
    decoded = codec.decode(frame + bytes(3), now_s=0).values
    for f in schema.fields:
        sent = values.get(f.name, [] if f.label == "repeated" else None)
        got = decoded.get(f.name, [] if f.label == "repeated" else None)
        if f.label == "repeated":
            assert len(got) == len(sent)
            pairs = list(zip(sent, got))
        else:
            pairs = [(sent, got)]
        for s, g in pairs:
            if s is None:
                assert g is None
            elif f.type == "float":
                assert abs(g - s) <= f.codec.resolution / 2 + 1e-4 * f.codec.resolution
            elif f.type == "double":
                assert g == pytest.approx(f.codec.quantize(s), abs=1e-9 * max(1.0, abs(s)))
                assert abs(g - s) <= f.codec.resolution / 2 + 1e-9 * max(1.0, abs(s))
            elif f.type == "bytes" and version == 3:
                assert g == s.ljust(f.codec.max_length, b"\0")
            else:
                assert g == s
    assert codec.encode("Random", decoded) == frame  # quantisation is idempotent
    assert _bitstring_read(frame, version, layout) == _comparable(decoded, layout)


# --- bitstring as an independent bit-level oracle -----------------------------------------------------------------

def _cl2(n: float) -> int:
    """ceil(log2(n)), 0 for n <= 1, from the number itself (not from the codec under test)."""
    n = math.ceil(n)
    return 0 if n <= 1 else (n - 1).bit_length()


class _LsbBits:
    """Reads a frame LSB first with bitstring: the frame is one little-endian integer, so bit i of the message is
    bit i of int.from_bytes(frame, "little"), i.e. index len - 1 - i of the big-endian bit string of the reversed
    bytes."""

    def __init__(self, frame: bytes, start_bit: int):
        self.bits = bitstring.Bits.from_bytes(frame[::-1])
        self.position = start_bit

    def read(self, width: int) -> int:
        if width == 0:
            return 0
        end = len(self.bits) - self.position
        self.position += width
        return self.bits[end - width:end].uint

    def read_bytes(self, count: int) -> bytes:
        return bytes(self.read(8) for _ in range(count))


def _bitstring_read(frame: bytes, version: int, layout: dict) -> dict:
    """Decode a Random frame from its field specs with the layout rules of dccl-encoding.md section 2."""
    id_bits = 8 if layout["id"] < 128 else 16
    head = _LsbBits(frame, 0)
    identifier = head.read(id_bits)
    assert identifier == (2 * layout["id"] if id_bits == 8 else 2 * layout["id"] + 1)
    reader = _LsbBits(frame, id_bits)  # no head fields: the body starts right after the id byte(s)
    out = {}
    for spec in layout["fields"]:
        label = spec["label"]
        if label == "repeated":
            count = reader.read(_cl2(spec["max_repeat"] - spec["min_repeat"] + 1)) + spec["min_repeat"]
            items = [_read_value(reader, spec, version, False) for _ in range(count)]
            out[spec["name"]] = [item for item in items if item is not None]
        elif label == "optional" and layout["presence"]:
            out[spec["name"]] = _read_value(reader, spec, version, False) if reader.read(1) else None
        else:
            out[spec["name"]] = _read_value(reader, spec, version, label == "optional")
    return out


def _read_value(reader: _LsbBits, spec: dict, version: int, optional: bool):
    kind = spec["type"]
    extra = 1 if optional else 0
    if kind in ("int64", "uint32", "double", "float"):
        res = 10.0 ** -spec.get("precision", 0)
        code = reader.read(_cl2((spec["max"] - spec["min"]) / res + 1 + extra))
        if optional and code == 0:
            return None
        steps = code - extra
        if kind == "float":
            return ("steps", steps)
        if kind == "double":
            return round(spec["min"] + steps * res, 9)
        return spec["min"] + int(steps * res) if res >= 1 else spec["min"] + int(steps / round(1 / res))
    if kind == "bool":
        code = reader.read(1 + extra)
        return None if optional and code == 0 else bool(code - extra)
    if kind == "enum":
        names = list(spec["values"])
        numbers = list(spec["values"].values())
        span = len(names) if spec["packed_enum"] else max(numbers) - min(numbers) + 1
        code = reader.read(_cl2(span + extra))
        if optional and code == 0:
            return None
        index = code - extra
        return names[index] if spec["packed_enum"] else names[numbers.index(index + min(numbers))]
    # strings and bytes
    length_bits = _cl2(spec["max_length"] + 1)
    if version == 3 and kind == "bytes":  # fixed length, presence bit if optional
        if optional and not reader.read(1):
            return None
        return reader.read_bytes(spec["max_length"])
    if version == 4 and optional and not reader.read(1):
        return None
    data = reader.read_bytes(reader.read(length_bits))
    if version == 3 and not data:
        return None  # v3 strings: empty is not set
    return data.decode() if kind == "string" else data


def _comparable(decoded: dict, layout: dict) -> dict:
    out = {}
    for spec in layout["fields"]:
        value = decoded.get(spec["name"], [] if spec["label"] == "repeated" else None)
        if spec["type"] == "double":
            value = [round(v, 9) for v in value] if isinstance(value, list) else None if value is None else round(value, 9)
        if spec["type"] == "float":  # compare the number of resolution steps above min
            res = 10.0 ** -spec["precision"]
            steps = lambda v: ("steps", round((v - spec["min"]) / res))  # noqa: E731
            value = [steps(v) for v in value] if isinstance(value, list) else None if value is None else steps(value)
        out[spec["name"]] = value
    return out
