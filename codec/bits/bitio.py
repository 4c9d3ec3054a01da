"""LSB-first bit strings, as DCCL lays them out: the message is one little-endian integer, the first field in
the lowest bits of byte 0. Plain Python integers are fast enough here (measured against bitstring in
bench/bench_codec.py) and need no dependency."""

from __future__ import annotations

from ..errors import DecodeError


class BitWriter:
    __slots__ = ("value", "length")

    def __init__(self) -> None:
        self.value = 0
        self.length = 0

    def write(self, code: int, bits: int) -> None:
        if bits:
            self.value |= (code & ((1 << bits) - 1)) << self.length
            self.length += bits

    def write_bytes(self, data: bytes) -> None:
        if data:
            self.value |= int.from_bytes(data, "little") << self.length
            self.length += 8 * len(data)

    def to_bytes(self) -> bytes:
        return self.value.to_bytes((self.length + 7) // 8, "little")


class BitReader:
    __slots__ = ("value", "position", "length")

    def __init__(self, data: bytes) -> None:
        self.value = int.from_bytes(data, "little")
        self.position = 0
        self.length = 8 * len(data)

    def read(self, bits: int) -> int:
        if self.position + bits > self.length:
            raise DecodeError(f"truncated frame: needed {bits} more bits at bit {self.position} of {self.length}")
        code = (self.value >> self.position) & ((1 << bits) - 1)
        self.position += bits
        return code

    def read_bytes(self, count: int) -> bytes:
        return self.read(8 * count).to_bytes(count, "little")


def ceil_log2(n: int) -> int:
    """DCCL's cl2: bits needed for n distinct codes (0 for n <= 1)."""
    return (int(n) - 1).bit_length() if n > 1 else 0
