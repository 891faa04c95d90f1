"""The kind and size of encoded image bytes (PNG, JPEG) read from their headers, without decoding the image.

Sizes are ``(width, height)`` in pixels. PNG: the signature and the IHDR chunk; JPEG: the SOI marker and the first
start-of-frame segment.
"""

from __future__ import annotations

__all__ = ["image_format_of", "image_size_of"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SIGNATURE = b"\xff\xd8\xff"


def image_format_of(data: bytes) -> str | None:
    """``"png"`` or ``"jpeg"`` from the first bytes of an encoded image, None for anything else."""
    if data.startswith(PNG_SIGNATURE):
        return "png"
    if data.startswith(JPEG_SIGNATURE):
        return "jpeg"
    return None


# JPEG start-of-frame markers (baseline, progressive, lossless ...); 0xC4 (DHT), 0xC8 (JPG), 0xCC (DAC) are not frames
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})  # TEM, RST0-7: no length field


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` of the first start-of-frame segment of a JPEG, walking the segments after SOI."""
    at = 2
    while at + 4 <= len(data):
        if data[at] != 0xFF:
            return None
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
        elif marker in _JPEG_STANDALONE:
            at += 2
        elif marker in _JPEG_SOF:
            if at + 9 > len(data):
                return None
            height, width = int.from_bytes(data[at + 5:at + 7], "big"), int.from_bytes(data[at + 7:at + 9], "big")
            return (width, height) if width and height else None
        elif marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            return None
        else:
            at += 2 + int.from_bytes(data[at + 2:at + 4], "big")
    return None


def image_size_of(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` in pixels from the header of png or jpeg bytes (PNG's IHDR, JPEG's start-of-frame), without
    decoding; None when the bytes are neither or the header is damaged or gives an empty image."""
    kind = image_format_of(data)
    if kind == "png":
        if len(data) < 24 or data[12:16] != b"IHDR":
            return None
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        return (width, height) if width and height else None
    return _jpeg_size(data) if kind == "jpeg" else None
