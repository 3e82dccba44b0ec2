import contextlib
import io
import mmap
import struct
import tempfile
import zipfile

import numpy as np
import pytest

from service.api.decode import DepthPart, _member, decode_depth, spooled_contents
from service.errors import InvalidCapture


def _npz(arr: np.ndarray, compressed: bool = True) -> bytes:
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, depth=arr)
    return buf.getvalue()


def _restated(data: bytes, field: str, value: int) -> bytes:
    """The archive with its one member's uncompressed size or CRC-32 stated as `value`, in the
    local header and the central directory alike."""
    local, central = data.index(b"PK\x03\x04"), data.index(b"PK\x01\x02")
    at = {"crc": (14, 16), "size": (22, 24)}[field]
    out = bytearray(data)
    for base, offset in zip((local, central), at, strict=True):
        struct.pack_into("<I", out, base + offset, value)
    return bytes(out)


@pytest.mark.parametrize("shape", [(0,), (10,), (3, 50, 60), (36, 48, 64)])
@pytest.mark.parametrize("compressed", [True, False])
def test_a_member_reads_as_zipfile_reads_it(shape, compressed):
    rng = np.random.default_rng(len(shape))
    arr = rng.integers(0, 4000, shape).astype(np.uint16)
    data = _npz(arr, compressed)
    zf = zipfile.ZipFile(io.BytesIO(data))
    member = _member(zf, data, "depth.npy")
    assert bytes(member) == zf.read("depth.npy")
    assert isinstance(member, bytes) or not member.flags.writeable
    if arr.ndim == 3:
        decoded = decode_depth([DepthPart("d.npz", data)], "mm")
        assert np.array_equal(decoded, arr) and not decoded.flags.writeable


def test_a_member_whose_stream_holds_more_than_stated_is_refused_without_inflating_it():
    arr = np.zeros((20, 100, 100), np.uint16)
    data = _restated(_npz(arr), "size", 1000)
    zf = zipfile.ZipFile(io.BytesIO(data))
    with pytest.raises(zipfile.BadZipFile, match="does not hold 1000 bytes"):
        _member(zf, data, "depth.npy")


def test_a_member_whose_stream_ends_before_the_stated_size_is_refused():
    arr = np.arange(5000, dtype=np.uint16)
    data = _restated(_npz(arr), "size", 2 * arr.nbytes)
    zf = zipfile.ZipFile(io.BytesIO(data))
    with pytest.raises(zipfile.BadZipFile, match="does not hold"):
        _member(zf, data, "depth.npy")


def test_a_member_with_a_wrong_crc_is_refused_and_the_request_gets_invalid_capture():
    arr = np.arange(3 * 40 * 50, dtype=np.uint16).reshape(3, 40, 50)
    data = _npz(arr)
    zf = zipfile.ZipFile(io.BytesIO(data))
    bad = _restated(data, "crc", zf.getinfo("depth.npy").CRC ^ 1)
    with pytest.raises(zipfile.BadZipFile, match="CRC"):
        _member(zipfile.ZipFile(io.BytesIO(bad)), bad, "depth.npy")
    with pytest.raises(InvalidCapture, match="not a valid zip archive"):
        decode_depth([DepthPart("d.npz", bad)], "mm")


def test_a_stream_cut_short_is_refused():
    arr = np.random.default_rng(1).integers(0, 4000, (3, 40, 50)).astype(np.uint16)
    data = _npz(arr)
    zf = zipfile.ZipFile(io.BytesIO(data))
    info = zf.getinfo("depth.npy")
    # The member's stream ends at half its stated length: the rest of the archive is read as
    # if it were the stream's.
    short = bytearray(data)
    start = len(data) - len(data[data.index(b"PK\x01\x02") :]) - info.compress_size
    short[start + info.compress_size // 2 : start + info.compress_size] = bytes(
        info.compress_size - info.compress_size // 2
    )
    with pytest.raises(zipfile.BadZipFile):
        _member(zipfile.ZipFile(io.BytesIO(bytes(short))), bytes(short), "depth.npy")


def test_a_truncated_archive_is_invalid_capture():
    data = _npz(np.arange(3 * 40 * 50, dtype=np.uint16).reshape(3, 40, 50))
    cut = data[:40] + data[-200:]  # the central directory kept, the member's data gone
    with pytest.raises(InvalidCapture):
        decode_depth([DepthPart("d.npz", cut)], "mm")


@contextlib.contextmanager
def _spool(write, max_size: int = 1 << 20):
    with tempfile.SpooledTemporaryFile(max_size=max_size) as spool:
        write(spool)
        spool.seek(0)
        yield spool


STACK = np.random.default_rng(7).integers(0, 4000, (12, 120, 160)).astype(np.uint16)  # 460 kB


@pytest.mark.parametrize(
    "write",
    [
        lambda f: np.save(f, np.tile(STACK, (3, 1, 1))),
        lambda f: np.savez_compressed(f, depth=np.tile(STACK, (3, 1, 1))),
        lambda f: np.savez(f, depth=np.tile(STACK, (3, 1, 1))),
    ],
    ids=["npy", "npz", "npz-stored"],
)
def test_a_part_spooled_to_disk_is_mapped_and_decodes_as_its_bytes(write):
    with _spool(write) as spool:
        contents = spooled_contents(spool)
        assert isinstance(contents, mmap.mmap)
        spool.seek(0)
        read = spool.read()
    # The spool is closed: the mapping holds its own descriptor.
    mapped = decode_depth([DepthPart("d", contents)], "mm")
    assert np.array_equal(mapped, decode_depth([DepthPart("d", read)], "mm"))
    assert np.array_equal(mapped, np.tile(STACK, (3, 1, 1))) and not mapped.flags.writeable


def test_a_part_in_memory_or_small_is_read_as_bytes():
    with _spool(lambda f: np.save(f, STACK), max_size=1 << 24) as in_memory:
        assert isinstance(spooled_contents(in_memory), bytes)
    with _spool(lambda f: np.save(f, STACK[:2]), max_size=1024) as small:  # on disk, < 1 MB
        assert small._rolled and isinstance(spooled_contents(small), bytes)


def test_a_mapped_npz_with_a_bad_crc_is_invalid_capture():
    data = _npz(np.tile(STACK, (3, 1, 1)), compressed=False)
    zf = zipfile.ZipFile(io.BytesIO(data))
    bad = _restated(data, "crc", zf.getinfo("depth.npy").CRC ^ 1)
    with _spool(lambda f: f.write(bad)) as spool, pytest.raises(InvalidCapture, match="zip"):
        decode_depth([DepthPart("d.npz", spooled_contents(spool))], "mm")
