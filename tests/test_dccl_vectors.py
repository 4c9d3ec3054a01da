"""Every hex vector of dccl-encoding.md sections 3, 4 and 6 (made with DCCL 4.2.0): encode -> same hex, decode ->
same values. Vectors marked `dccl` exercise DCCL's non-strict behaviour and use that policy explicitly."""

from pathlib import Path

import pytest

from codec.bits import Codec, load_schema, loads_schema

SCHEMAS = load_schema(Path(__file__).parent / "checkvalues" / "dccl_schemas.toml")
CODEC = Codec(SCHEMAS)
NOW = 1700000000.0  # the reference clock for time-of-day fields

# (message, values, hex, policy, expected decoded values (None = same as values))
VECTORS = [
    ("NavigationReport", {"x": 450, "y": 550, "z": -100, "veh_class": "AUV", "battery_ok": True}, "f834987170463213", "strict", None),
    ("CommandMessage", {"destination": 3, "sonar_power": "LOW", "speed": 1.2, "waypoint_depth": [10, 15, 10, 12]}, "fa03462a8fc200", "strict", None),
    ("Empty2", {}, "04", "strict", None),
    ("Empty127", {}, "fe", "strict", None),
    ("Empty128", {}, "0101", "strict", None),
    ("Empty10000", {}, "214e", "strict", None),
    ("Opt4", {"d": False}, "140000", "strict", None),
    ("Opt4", {"a": 0, "b": False, "c": -1, "d": True}, "142920", "strict", None),
    ("Opt4", {"a": 6, "b": True, "c": 1, "d": True}, "143739", "strict", None),
    ("Opt4", {"a": 7, "d": True}, "140020", "dccl", {"d": True}),
    ("Str4", {"r": ""}, "1600", "strict", None),
    ("Str4", {"r": "HELLO"}, "168554c4c4f404", "strict", None),
    ("Str4", {"r": "HELLO", "o": ""}, "168554c4c4f41400", "strict", None),
    ("Str4", {"r": "HELLO", "o": "HI"}, "168554c4c4f454909200", "strict", None),
    ("Str4", {"r": "HELLO WORLD!"}, "168a54c4c4f40472f524c504", "dccl", {"r": "HELLO WORL"}),
    ("Str3", {"r": "HELLO"}, "188554c4c4f404", "strict", None),
    ("Str3", {"r": "HELLO", "o": "HI"}, "188554c4c4f4244849", "strict", None),
    ("Str3", {"r": ""}, "1800", "strict", {}),
    ("Rep4", {}, "1a0000", "dccl", {"v": [], "w": [0, 0]}),
    ("Rep4", {"v": [1, 2, 3], "w": [7]}, "1a8bc601", "dccl", {"v": [1, 2, 3], "w": [7, 0]}),
    ("Rep4", {"v": [1, 2, 3, 4, 5], "w": [1, 2, 3, 4, 5]}, "1a8dc61e8d05", "strict", None),
    ("Round4", {"x": 0.125}, "1c71", "strict", {"x": 0.13}),
    ("Round4", {"x": -0.125}, "1c58", "strict", {"x": -0.12}),
    ("Round4", {"x": 0.005}, "1c65", "strict", {"x": 0.01}),
    ("Round4", {"x": -0.005}, "1c64", "strict", {"x": 0.0}),
    ("Round4", {"x": 1.005}, "1cc8", "strict", {"x": 1.0}),
    ("Round4", {"x": 2.675}, "1c00", "dccl", {"x": -1.0}),
    ("Round4", {"x": 1.5}, "1c00", "dccl", {"x": -1.0}),
    ("Nest4", {"t": {"k": 2}}, "1e04", "strict", {"t": {"k": 2}, "u": []}),
    ("Nest4", {"s": {"k": 1}, "t": {"k": 2}, "u": [{"k": 3}, {"k": 0}]}, "1ed301", "strict", None),
    ("Oneof4", {"z": True}, "2004", "strict", None),
    ("Oneof4", {"p": 9, "z": False}, "2025", "strict", None),
    ("Oneof4", {"q": True, "z": False}, "2006", "strict", None),
    ("Oneof4", {"r": 0.7, "z": True}, "205f", "strict", None),
    ("Pres4", {}, "2200", "strict", None),
    ("Pres4", {"a": 5}, "220b00", "strict", None),
    ("Pres4", {"a": 1000, "b": 0}, "22d10f00", "strict", None),
    ("Enum4", {"packed": "AUV", "unpacked": "AUV"}, "241c", "strict", None),
    ("Enum4", {"packed": "SHIP", "unpacked": "SHIP"}, "2402", "strict", None),
    ("Bytes3", {"c": b"\xab\xcd"}, "2a569b01", "strict", None),
    ("Bytes3", {"b": b"\x01\x02", "c": b"\xab\xcd"}, "2a03040000569b01", "strict", {"b": b"\x01\x02\x00\x00", "c": b"\xab\xcd"}),
    ("Bytes4", {"b": b"\x01\x02"}, "28152000", "strict", None),
    ("Opt2", {}, "2c000000", "strict", {"m": {"k": 0}, "v": []}),
    ("Opt2", {"a": 3, "v": [1, 2], "s": "AB", "m": {"k": 1}}, "2cd420102414", "strict", None),
    ("Time4", {"t": 1700000000.4, "tu": 1700000000123456, "st": 0.0}, "2680387500adb903", "strict",
     {"t": 1700000000.0, "tu": 1700000000123460, "st": 3.5}),
]


def _normalised(values: dict, message: str) -> dict:
    """Fill the defaults a decode yields for unset repeated fields, so expectations stay readable."""
    schema = SCHEMAS[message]
    out = {}
    for f in schema.fields:
        if f.name in values:
            out[f.name] = values[f.name]
        elif f.label == "repeated" and f.codec is not None:
            out[f.name] = []
    return out


@pytest.mark.parametrize("message,values,hex_string,policy,expected", VECTORS, ids=[f"{v[0]}-{v[2]}" for v in VECTORS])
def test_vector_encodes_and_decodes_exactly(message, values, hex_string, policy, expected):
    assert CODEC.encode(message, values, policy=policy).hex() == hex_string
    decoded = CODEC.decode(bytes.fromhex(hex_string), policy=policy, now_s=NOW)
    assert decoded.name == message
    want = _normalised(values if expected is None else expected, message)
    got = _normalised(decoded.values, message)
    assert got.keys() == want.keys()
    for key, value in want.items():
        assert got[key] == (pytest.approx(value, abs=1e-9) if isinstance(value, float) else value), key


_ENV_TEMPLATE = """
[[message]]
name = "EofCoef"
field = [
  {{ name = "num", type = "int32", label = "required", min = 1, max = 7 }},
  {{ name = "coef", type = "double", label = "required", min = -10, max = 10, precision = {p} }},
]
[[message]]
name = "EnvUpdate"
id = 124
max_bytes = 32
field = [
  {{ name = "_time", type = "double", label = "required", codec = "dccl.time"{head} }},
  {{ name = "_src_id", type = "int32", label = "required", min = 0, max = 31{head} }},
  {{ name = "_rcv_id", type = "int32", label = "required", min = 0, max = 31{head} }},
  {{ name = "update", type = "EofCoef", label = "repeated", max_repeat = 7 }},
]
"""

P2 = [3.14, -0.5, 9.99, -10, 0, 1.23, -7.77]
P3 = [3.141, -0.5, 9.999, -10, 0, 1.234, -7.777]


@pytest.mark.parametrize(
    "precision,in_head,coefs,hex_string",
    [
        (2, False, P2, "f88038c338441adbe9f90300d1d731fa1b"),
        (2, True, P2, "f88038c3008748633b3d7f0020fa3a467f03"),
        (3, False, P3, "f88038c338aa66e128e9c3390000214e155ff91501"),
        (3, True, P3, "f88038c30047d52c1c257d38070020c4a9e22bbf2200"),
        (2, False, [None, -0.5], "f88038c3486c07"),
    ],
)
def test_environment_update_vectors_of_section_6(precision, in_head, coefs, hex_string):
    schema = loads_schema(_ENV_TEMPLATE.format(p=precision, head=", in_head = true" if in_head else ""))
    codec = Codec(schema)
    updates = [{"num": i + 1, "coef": c} for i, c in enumerate(coefs) if c is not None]
    values = {"_time": 1700000000.0, "_src_id": 1, "_rcv_id": 3, "update": updates}
    assert codec.encode("EnvUpdate", values).hex() == hex_string
    decoded = codec.decode(bytes.fromhex(hex_string), now_s=NOW).values
    assert decoded["_time"] == 1700000000.0 and decoded["_src_id"] == 1 and decoded["_rcv_id"] == 3
    assert [u["num"] for u in decoded["update"]] == [u["num"] for u in updates]
    assert [u["coef"] for u in decoded["update"]] == pytest.approx([u["coef"] for u in updates], abs=1e-9)
