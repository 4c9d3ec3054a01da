"""The field-codec registry: a schema's `codec` names a registered field codec, for the codec versions it serves."""

import pytest

from codec.bits import Codec, codec_names, loads_schema, register_field_codec
from codec.bits.fields import StaticCodec
from codec.bits.schema import FIELD_CODECS
from codec.errors import SchemaError

SCHEMA = """
[[message]]
name = "Probe"
id = 99
codec_version = {version}
[[message.field]]
name = "answer"
type = "int32"
label = "required"
codec = "{codec}"
"""


@pytest.fixture
def constant_codec():
    register_field_codec("test.fortytwo", lambda f: StaticCodec(f.name, 42), versions=(4,))
    yield "test.fortytwo"
    for key in [k for k in FIELD_CODECS if k[0] == "test.fortytwo"]:
        del FIELD_CODECS[key]


def test_a_registered_codec_serves_the_fields_that_name_it(constant_codec):
    codec = Codec(loads_schema(SCHEMA.format(version=4, codec=constant_codec)))
    data = codec.encode("Probe", {"answer": 42})
    assert codec.decode(data, now_s=0.0).values == {"answer": 42} and codec.size("Probe") == (1, 1)  # the id byte alone
    with pytest.raises(SchemaError, match=r"codec 'test.fortytwo' serves codec_version \[4\], not 3"):
        loads_schema(SCHEMA.format(version=3, codec=constant_codec))


def test_the_dccl_codecs_are_registered_and_an_unknown_one_is_named():
    assert codec_names()[:6] == ["dccl.default2", "dccl.default3", "dccl.default4", "dccl.time", "dccl.static", "dccl.presence"]
    with pytest.raises(SchemaError, match="unknown codec 'dccl.nonsense'; supported: .*dccl.default4"):
        loads_schema(SCHEMA.format(version=4, codec="dccl.nonsense"))
    with pytest.raises(SchemaError, match="dccl.presence needs codec_version 3 or 4"):
        loads_schema(SCHEMA.format(version=2, codec="dccl.presence"))
