"""What a receiver log is, by its first bytes — without importing the readers (start-up time).

``sniff_rinex``: RINEX observation or navigation, also through gzip, unix compress (.Z) and
Hatanaka compact RINEX; ``sniff_rtcm``: RTCM 3 frames. u-blox UBX is recognised by
``decode.ubx.sniff_ubx`` (numpy only).
"""

from __future__ import annotations

import zlib


def is_crinex(head: bytes) -> bool:
    """A Hatanaka compact RINEX header line."""
    first = head.split(b"\n", 1)[0]
    return b"CRINEX VERS" in first[60:] or first.startswith(b"1.0                 COMPACT RINEX")


def _sniff_decompress(head: bytes) -> bytes:
    if head[:2] == b"\x1f\x8b":
        try:
            return zlib.decompressobj(wbits=31).decompress(head)
        except zlib.error:
            return b""
    if head[:2] == b"\x1f\x9d":
        try:
            import ncompress

            return ncompress.decompress(head)
        except Exception:  # noqa: BLE001 - a truncated .Z head may not decode: try the whole stream later
            return b""
    return head


def sniff_rinex(head: bytes) -> str | None:
    """'obs' | 'nav' | None from the first ~4 kB of a file (gzip / .Z / Hatanaka looked through)."""
    try:
        data = _sniff_decompress(head)
        lines = data.lstrip(b"\xef\xbb\xbf").split(b"\n")
        if lines and is_crinex(lines[0]):
            lines = lines[2:]  # compact RINEX keeps the RINEX header verbatim after its 2 lines
        if not lines:
            return None
        first = lines[0].rstrip(b"\r")
        if b"RINEX VERSION / TYPE" not in first[60:]:
            return None
        float(first[:9])
        kind = first[20:21].upper()
        if kind == b"O":
            return "obs"
        if kind in (b"N", b"G", b"H"):
            return "nav"
    except (ValueError, IndexError):
        return None
    return None


def sniff_rtcm(head: bytes) -> bool:
    """An RTCM 3 stream: a frame (0xD3, six zero bits, 10-bit length, CRC-24Q) within the first 1 kB
    whose next frame also checks, or that ends the head (pyrtcm's CRC, imported only for a candidate)."""
    i = head.find(b"\xd3")
    while 0 <= i < 1024:
        n = ((head[i + 1] & 0x03) << 8 | head[i + 2]) + 6 if i + 3 <= len(head) else 0
        if n and not head[i + 1] & 0xFC and i + n <= len(head):
            from pyrtcm.rtcmhelpers import calc_crc24q

            if calc_crc24q(head[i : i + n]) == 0:
                j = i + n
                if j == len(head):
                    return True
                m = ((head[j + 1] & 0x03) << 8 | head[j + 2]) + 6 if j + 3 <= len(head) else 0
                if head[j : j + 1] == b"\xd3" and (j + m > len(head) or calc_crc24q(head[j : j + m]) == 0):
                    return True
        i = head.find(b"\xd3", i + 1)
    return False
