"""Crafted MCAP chunks for the hostile-input tests, built byte by byte.

Independent of softcontact: a zstd frame of RLE blocks (4 bytes per 128 KiB of zeros, so a
262 KB file inflates to 8 GiB), lz4 frames of zeros, and a Chunk record spliced into a valid
MCAP file written by mcap's own writer.
"""

from __future__ import annotations

import struct

_ZSTD_MAGIC = struct.pack("<I", 0xFD2FB528)
_RLE_BLOCK = 128 * 1024


def zstd_zeros(n_bytes: int, *, declare: int | None = None) -> bytes:
    """A zstd frame inflating to ``n_bytes`` zero bytes (RLE blocks). ``declare``: the content
    size written in the frame header (None: no content size, a 128 KiB window)."""
    # Frame header descriptor: no content size (0x00) or a 4-byte one (0x80); window 2^17.
    header = bytes([0x00, 0x38]) if declare is None else bytes([0x80, 0x38])
    header += b"" if declare is None else struct.pack("<I", declare)
    blocks = bytearray()
    left = n_bytes
    while left > 0:
        size = min(left, _RLE_BLOCK)
        left -= size
        last = 1 if left == 0 else 0
        blocks += (last | (1 << 1) | (size << 3)).to_bytes(3, "little") + b"\x00"
    return _ZSTD_MAGIC + header + bytes(blocks)


def chunk_record(
    payload: bytes, *, compression: str, uncompressed_size: int, crc: int = 0
) -> bytes:
    """A Chunk record (opcode 6) holding ``payload`` as its compressed records."""
    comp = compression.encode()
    body = (
        struct.pack("<QQQI", 0, 0, uncompressed_size, crc)
        + struct.pack("<I", len(comp))
        + comp
        + struct.pack("<Q", len(payload))
        + payload
    )
    return bytes([6]) + struct.pack("<Q", len(body)) + body


def splice_before_data_end(mcap: bytes, record: bytes) -> bytes:
    """Insert ``record`` just before the DataEnd record (opcode 0x0F) of an MCAP file without
    a summary section, walking its records."""
    pos = 8
    while pos + 9 <= len(mcap):
        op = mcap[pos]
        (length,) = struct.unpack_from("<Q", mcap, pos + 1)
        if op == 0x0F:
            return mcap[:pos] + record + mcap[pos:]
        pos += 9 + length
    raise ValueError("no DataEnd record")
