"""The bounded bit-packed message codec, wire-compatible with DCCL v4 (and v3, v2) default codecs."""

from .auth import Authenticator, ReplayGuard
from .fields import Policy
from .message import Codec, Decoded
from .schema import MessageSchema, SchemaSet, load_schema, loads_schema

__all__ = ["Authenticator", "ReplayGuard", "Policy", "Codec", "Decoded", "MessageSchema", "SchemaSet", "load_schema", "loads_schema"]
