"""Worst- and best-case sizes of a message, computed from the schema alone (no value needed)."""

from __future__ import annotations

from .bitio import ceil_log2


def field_bits(f, worst: bool) -> int:
    """Bits a field takes in its message body, at most (`worst`) or at least."""
    if f.codec is None or f.oneof:
        return 0
    measure = f.codec.max_bits if worst else f.codec.min_bits
    version = f.version
    if f.label == "repeated":
        if version == 2:
            return f.max_repeat * measure(True)
        count_bits = ceil_log2(f.max_repeat - f.min_repeat + 1)
        return count_bits + (f.max_repeat if worst else f.min_repeat) * measure(False)
    if f.label == "required":
        return measure(False)
    if f.presence:
        return 1 + measure(False) if worst else 1
    return measure(True)


def oneof_bits(schema, worst: bool) -> int:
    total = 0
    for members in schema.oneofs.values():
        total += ceil_log2(len(members) + 1)
        sizes = [next(f for f in schema.fields if f.name == m).codec for m in members]
        chosen = [c.max_bits(False) if worst else c.min_bits(False) for c in sizes]
        total += max(chosen) if worst else 0
    return total


def fields_bits(schema, worst: bool, head: bool | None = None) -> int:
    """All fields of a message (head only, body only, or all when `head` is None); oneofs count with the body."""
    total = 0
    for f in schema.fields:
        if head is None or f.in_head == head:
            total += field_bits(f, worst)
    if head is not True:
        total += oneof_bits(schema, worst)
    return total


def message_size(schema) -> tuple[int, int]:
    """(min_bytes, max_bytes) on the wire: ceil(head bits / 8) + ceil(body bits / 8)."""
    sizes = []
    for worst in (False, True):
        head = schema.id_bits + fields_bits(schema, worst, head=True)
        body = fields_bits(schema, worst, head=False)
        sizes.append((head + 7) // 8 + (body + 7) // 8)
    return sizes[0], sizes[1]
