"""A minimal reader of viser 1.1.1's server -> client wire format (tests and benchmarks).

One WebSocket binary message is::

    [8 B] length of the msgpack payload after decompression (little-endian uint64)
    [8 B] length of the zstd-compressed payload              (little-endian uint64)
    [N B] zstd(msgpack {"messages": [...], "timestampSec": float,
                        "binaryBufferLengths": [...]})
    [...] the binary buffers, each starting on an 8-byte boundary

Each message is a dict with a ``type`` (the Python class name, e.g. ``SetPositionMessage``);
numpy arrays appear as ``{"__binary_index": i, "dtype": "<f4"}`` placeholders.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgspec
import zstandard

_DECOMPRESSOR = zstandard.ZstdDecompressor()


@dataclass(frozen=True)
class Window:
    """One decoded message window: its messages, raw size and binary buffers."""

    messages: list[dict[str, Any]]
    size: int  # bytes on the wire
    buffers: list[memoryview]


def decode_window(raw: bytes) -> Window:
    """Decode one binary WebSocket message of viser's broadcast stream."""
    if len(raw) < 16:
        raise ValueError(f"a viser window has a 16-byte header; got {len(raw)} bytes")
    inner_len = int.from_bytes(raw[0:8], "little")
    comp_len = int.from_bytes(raw[8:16], "little")
    inner = _DECOMPRESSOR.decompress(raw[16 : 16 + comp_len], max_output_size=inner_len)
    payload = msgspec.msgpack.decode(inner)
    view, offset, buffers = memoryview(raw), 16 + comp_len, []
    for length in payload.get("binaryBufferLengths", ()):
        offset += (8 - offset % 8) % 8
        buffers.append(view[offset : offset + length])
        offset += length
    return Window(list(payload["messages"]), len(raw), buffers)


def positions(window: Window, name: str) -> list[tuple[float, float, float]]:
    """Every position the window sets on the scene node ``name``."""
    return [
        (float(m["position"][0]), float(m["position"][1]), float(m["position"][2]))
        for m in window.messages
        if m.get("type") == "SetPositionMessage" and m.get("name") == name
    ]
