"""MCAP chunk compression: the codecs the writer offers (zstd, lz4, none) and the decoders the scanner uses.

This is MCAP's own chunk compression, invisible to rosbag2 (``metadata.yaml`` keeps
``compression_format: ''``). The compressed streams carry their own checksum (zstd frame checksum,
lz4 content checksum), so a damaged chunk fails to decode instead of giving wrong bytes. No rclpy.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

try:
    from compression import zstd  # Python >= 3.14
except ImportError:
    from backports import zstd  # what rosbags uses before 3.14
from lz4.frame import LZ4FrameDecompressor
from lz4.frame import compress as _lz4_compress
from lz4.frame import decompress as _lz4_decompress

__all__ = ["CHUNK_COMPRESSIONS", "check_compression", "compressor", "decompress", "decompress_prefix", "zstd"]

# MCAP chunk compressions the writer offers -> the range of its compression_level (None: library default).
CHUNK_COMPRESSIONS = {"zstd": (1, 22), "lz4": (0, 16), "none": None}


def check_compression(storage: str, compression: str | None, level: int | None) -> str:
    """The chunk compression to use ('zstd', 'lz4' or 'none'); ValueError naming the bad argument."""
    if compression is None:
        compression = "zstd" if storage == "mcap" else "none"
    if compression not in CHUNK_COMPRESSIONS:
        raise ValueError(f"compression must be one of {sorted(CHUNK_COMPRESSIONS)}, got {compression!r}")
    if storage != "mcap" and compression != "none":
        raise ValueError(f"compression {compression!r} is MCAP chunk compression; storage {storage!r} takes 'none'")
    if level is not None:
        limits = CHUNK_COMPRESSIONS[compression]
        if limits is None:
            raise ValueError("compression_level needs compression 'zstd' or 'lz4', not 'none'")
        if isinstance(level, bool) or not isinstance(level, int) or not limits[0] <= level <= limits[1]:
            raise ValueError(
                f"compression_level for {compression} must be an int in [{limits[0]}, {limits[1]}], got {level!r}"
            )
    return compression


def compressor(compression: str, level: int | None) -> Callable[[bytes], bytes] | None:
    """The chunk compressor for a checked compression name (None for 'none': uncompressed chunks).

    zstd at ``level`` (None: zstd's default, 3) with the frame checksum; lz4 frames at ``level``
    (None: 0, the fast mode) with the content checksum. Both are deterministic.
    """
    if compression == "zstd":
        options = {
            zstd.CompressionParameter.compression_level: zstd.COMPRESSION_LEVEL_DEFAULT if level is None else level,
            zstd.CompressionParameter.checksum_flag: 1,
        }
        return partial(zstd.compress, options=options)
    if compression == "lz4":
        return partial(_lz4_compress, compression_level=0 if level is None else level, content_checksum=True)
    return None


def decompress_prefix(data: bytes | memoryview, compression: str) -> bytes:
    """What a streaming decoder gets out of the start of a compressed chunk (b'' if nothing decodes)."""
    try:
        if compression == "zstd":
            return zstd.ZstdDecompressor().decompress(data)
        if compression == "lz4":
            return LZ4FrameDecompressor().decompress(data)
    except (zstd.ZstdError, RuntimeError, ValueError):
        return b""  # the stream is damaged before its first whole block
    return b""  # an unknown compression: nothing to salvage


def decompress(data: bytes, compression: str, usize: int) -> bytes:
    """A whole chunk's records; ValueError if it does not decode or its size is not ``usize``."""
    if compression == "":
        return data
    out: bytes
    try:
        if compression == "zstd":
            out = zstd.decompress(data)
        elif compression == "lz4":
            out = _lz4_decompress(data)
        else:
            raise ValueError(f"unsupported chunk compression {compression!r}")
    except (zstd.ZstdError, RuntimeError) as exc:
        raise ValueError(str(exc)) from exc
    if len(out) != usize:
        raise ValueError(f"decompressed {len(out)} bytes, header says {usize}")
    return out
