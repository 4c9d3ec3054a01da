"""The bounded bit-packed message codec, wire-compatible with DCCL v4 (and v3, v2) default codecs."""

from .auth import Authenticator, ReplayGuard
from .fields import Policy
from .keyfile import KeyFileError, read_key, write_key
from .message import Codec, Decoded
from .schema import FieldRequest, MessageSchema, SchemaSet, codec_names, load_schema, loads_schema, register_field_codec

__all__ = ["Authenticator", "ReplayGuard", "KeyFileError", "read_key", "write_key", "Policy", "Codec", "Decoded", "MessageSchema", "SchemaSet", "load_schema", "loads_schema",
           "FieldRequest", "register_field_codec", "codec_names"]
