"""Decoding of the wire formats (meta JSON, npy, npz, PNG, PLY, PCD) into validated inputs."""

from __future__ import annotations

import io
import json
import mmap
import os
import struct
import tokenize
import zipfile
import zlib
from dataclasses import dataclass
from typing import IO, Any, TypeVar, cast

import numpy as np
from PIL import Image
from pydantic import BaseModel, ValidationError
from scipy.spatial.transform import Rotation

from service.api.schemas import (
    DEPTH_UNITS,
    ClassifyMeta,
    IntrinsicsIn,
    PoseIn,
    RegionIn,
    SessionFrames,
)
from service.errors import InvalidCapture, InvalidMeta, InvalidPointCloud, UnsupportedMedia
from service.pipeline.capture import Capture, Intrinsics, validate_capture
from service.pipeline.segment import Region

NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK\x03\x04"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MAX_DECODED_BYTES = 1 << 30
MAX_PNG_SIDE = 4096
MAX_META_BYTES = 4 * 1024 * 1024
M = TypeVar("M", bound=BaseModel)
QUATERNION_NORM_TOLERANCE = 1e-3


# A part's contents: its bytes, or its spool file mapped read-only (`spooled_contents`).
Contents = bytes | mmap.mmap


@dataclass(frozen=True)
class DepthPart:
    filename: str
    data: Contents


MAP_FROM_BYTES = 1 << 20  # a part spooled to disk and at least this large is mapped, not read


def spooled_contents(file: IO[bytes]) -> Contents:
    """A multipart part's contents from its spool (a `SpooledTemporaryFile` as Starlette makes
    it, positioned at its start): a part that went to disk is mapped read-only, so its pages
    come from the page cache as the pipeline reads them, instead of being copied into a fresh
    buffer first. A 55 MB part (90 VGA views) is read in 49 ms, each of its pages faulted into
    new memory, and mapped in 3 (measured with a pass over it). The mapping holds its own file
    descriptor: it stays valid after the spool is closed, until its last array is freed. A
    part held in memory, or a file that cannot be mapped, is read as it was."""
    rolled = getattr(file, "_rolled", None)  # SpooledTemporaryFile's: on disk
    if rolled:
        try:
            fd = file.fileno()
            if file.tell() == 0 and os.fstat(fd).st_size >= MAP_FROM_BYTES:
                return mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError, io.UnsupportedOperation):
            pass
    return file.read()


def _check_npy_header(
    data: Contents | np.ndarray, what: str
) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """Refuse an .npy whose header promises more bytes than the part holds, before any array
    of that size is allocated; else its (shape, Fortran order, dtype, data offset). `data` is
    bytes, a mapped spool, or a uint8 buffer (an inflated .npz member)."""
    # BytesIO shares a bytes object; any other buffer it would copy whole, so only its head.
    if isinstance(data, bytes):
        head = data
    elif isinstance(data, np.ndarray):
        head = data[:NPY_HEADER_MAX].tobytes()
    else:
        head = data[:NPY_HEADER_MAX]
    buf = io.BytesIO(head)
    try:
        version = np.lib.format.read_magic(buf)
        read = (
            np.lib.format.read_array_header_1_0
            if version == (1, 0)
            else np.lib.format.read_array_header_2_0
        )
        shape, fortran_order, dtype = read(buf)
    except (ValueError, OSError, EOFError, SyntaxError, TypeError, tokenize.TokenError) as exc:
        raise InvalidCapture(f"the {what} has no readable .npy header: {exc}") from exc
    if dtype.hasobject:
        raise InvalidCapture(f"the {what} holds Python objects; send numbers.")
    claimed = int(np.prod(shape, dtype=np.float64) * dtype.itemsize)
    if claimed > len(data) - buf.tell():
        raise InvalidCapture(
            f"the {what}'s header claims shape {tuple(shape)} ({claimed} bytes) but the part "
            f"holds {len(data) - buf.tell()} bytes of data."
        )
    return tuple(int(n) for n in shape), bool(fortran_order), dtype, buf.tell()


def _load_npy(data: Contents | np.ndarray, what: str = ".npy depth part") -> np.ndarray:
    """The array, read in place from the part's bytes (no copy; read-only): what `np.load`
    gives, without a second copy of a stack of tens of megabytes."""
    shape, fortran_order, dtype, offset = _check_npy_header(data, what)
    count = int(np.prod(shape, dtype=np.int64))
    try:
        flat = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    except ValueError as exc:
        raise InvalidCapture(f"the {what} could not be read: {exc}") from exc
    return flat.reshape(shape[::-1]).T if fortran_order else flat.reshape(shape)


_ZIP_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, zlib.error,
               NotImplementedError, RuntimeError, ValueError)  # fmt: skip


_LOCAL_HEADER = struct.Struct("<4s22xHH")  # signature ... file name length, extra field length
_INFLATE_STEP = 1 << 18  # bytes of a deflate stream inflated a call
NPY_HEADER_MAX = 1 << 20  # the .npy header of a buffer that is not bytes is read from this much


def _member(zf: zipfile.ZipFile, data: Contents, name: str) -> bytes | np.ndarray:
    """The member `name` of the archive `data`, with the bytes `zf.read(name)` gives, read-only.

    - deflated (`np.savez_compressed`): inflated into one buffer of the size the archive
      states, its CRC-32 checked as it comes, instead of zipfile's chunks joined (the sample
      capture's 22 MB: 70-97 -> about 45 ms). Never more than one byte past the stated size is
      inflated; a stream that ends before it or goes on past it is refused;
    - stored (`np.savez`): the member's bytes where they lie, its CRC-32 checked;
    - anything else: zipfile's own reader.

    A member whose CRC differs is refused, as zipfile refuses it."""
    info = zf.getinfo(name)
    kind = info.compress_type
    if kind not in (zipfile.ZIP_DEFLATED, zipfile.ZIP_STORED) or info.flag_bits & 0x1:
        # bzip2, lzma or encrypted: zipfile's own reader, which cannot read from a mapping
        if isinstance(data, bytes):
            return zf.read(name)
        with zipfile.ZipFile(io.BytesIO(bytes(data))) as copy:
            return copy.read(name)
    view = memoryview(data)
    header = bytes(view[info.header_offset : info.header_offset + _LOCAL_HEADER.size])
    if len(header) < _LOCAL_HEADER.size:
        raise zipfile.BadZipFile(f"{name}: truncated local header")
    signature, name_length, extra_length = _LOCAL_HEADER.unpack(header)
    if signature != ZIP_MAGIC:
        raise zipfile.BadZipFile(f"{name}: bad local header signature")
    start = info.header_offset + _LOCAL_HEADER.size + name_length + extra_length
    stream = view[start : start + info.compress_size]
    if kind == zipfile.ZIP_STORED:  # the member's bytes in place, read-only
        if len(stream) != info.file_size or info.compress_size != info.file_size:
            raise zipfile.BadZipFile(f"{name}: truncated stored member")
        if zlib.crc32(stream) != info.CRC:
            raise zipfile.BadZipFile(f"Bad CRC-32 for file {name!r}")
        return np.frombuffer(stream, np.uint8)
    size = info.file_size
    out = np.empty(size, np.uint8)
    inflater = zlib.decompressobj(-zlib.MAX_WBITS)
    at = fed = crc = 0
    # In pieces of the stream, each inflated at most to one byte past what is left: the output
    # is bounded whatever the stream holds (deflate reaches 1032:1), and written in place.
    while not inflater.eof and (fed < len(stream) or inflater.unconsumed_tail):
        if inflater.unconsumed_tail:
            piece = inflater.decompress(inflater.unconsumed_tail, size - at + 1)
        else:
            piece = inflater.decompress(stream[fed : fed + _INFLATE_STEP], size - at + 1)
            fed += _INFLATE_STEP
        if at + len(piece) > size:
            break
        out[at : at + len(piece)] = np.frombuffer(piece, np.uint8)
        crc = zlib.crc32(piece, crc)
        at += len(piece)
    if at != size or not inflater.eof:
        raise zipfile.BadZipFile(f"{name}: its deflate stream does not hold {size} bytes")
    if crc != info.CRC:
        raise zipfile.BadZipFile(f"Bad CRC-32 for file {name!r}")
    out.flags.writeable = False  # as zipfile's bytes: a request's stack is read-only
    return out


def _load_npz(data: Contents) -> np.ndarray:
    try:
        # A mapped spool is read as a file in place (mmap seeks, tells and reads).
        source = io.BytesIO(data) if isinstance(data, bytes) else cast(IO[bytes], data)
        with zipfile.ZipFile(source) as zf:
            infos = zf.infolist()
            names = {i.filename.removesuffix(".npy"): i.filename for i in infos}
            oversized = sum(i.file_size for i in infos) > MAX_DECODED_BYTES
            key = "depth" if "depth" in names else next(iter(names)) if len(names) == 1 else None
            member = _member(zf, data, names[key]) if key is not None and not oversized else b""
    except _ZIP_ERRORS as exc:
        raise InvalidCapture(f"the .npz depth part is not a valid zip archive: {exc}") from exc
    if oversized:
        raise InvalidCapture("the .npz depth part decompresses to more than 1 GiB.")
    if key is None:
        raise InvalidCapture(f"the .npz holds {list(names)}; name the depth stack 'depth'.")
    return _load_npy(member, f".npz member {key!r}")


def _load_png(data: Contents, name: str) -> np.ndarray:
    try:
        with Image.open(io.BytesIO(data)) as img:
            if max(img.size) > MAX_PNG_SIDE:
                raise InvalidCapture(f"{name} is {img.size[0]}x{img.size[1]}, over the limit.")
            if img.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise InvalidCapture(
                    f"{name} is a {img.mode} PNG; depth PNGs must be 16-bit greyscale millimetres."
                )
            arr = np.asarray(img)
    except (OSError, SyntaxError, Image.DecompressionBombError) as exc:
        raise InvalidCapture(f"{name} is not a readable PNG: {exc}") from exc
    if arr.dtype != np.uint16:
        if arr.min() < 0 or arr.max() > 65535:
            raise InvalidCapture(f"{name} holds values outside 16 bits.")
        arr = arr.astype(np.uint16)
    return arr


def decode_depth(parts: list[DepthPart], depth_unit: str) -> np.ndarray:
    """Decode the depth parts to an (N, H, W) stack: float32 metres, or uint16 millimetres
    (kept as they are: `Capture.frame_m` converts each frame when it is segmented)."""
    if not parts:
        raise InvalidCapture("the request has no depth part.")
    kinds = []
    for p in parts:
        head = p.data[:8]
        if head.startswith(NPY_MAGIC):
            kinds.append("npy")
        elif head.startswith(ZIP_MAGIC):
            kinds.append("npz")
        elif head.startswith(PNG_MAGIC):
            kinds.append("png")
        else:
            raise UnsupportedMedia(
                f"depth part {p.filename!r} is neither .npy, .npz nor 16-bit PNG."
            )
    if len(parts) > 1 and set(kinds) != {"png"}:
        raise InvalidCapture("send one .npy/.npz stack, or one 16-bit PNG part per frame.")
    if kinds[0] == "png":
        frames = [_load_png(p.data, p.filename) for p in parts]
        if len({f.shape for f in frames}) != 1:
            raise InvalidCapture("the PNG frames differ in size.")
        stack: np.ndarray = np.stack(frames)
    else:
        stack = _load_npy(parts[0].data) if kinds[0] == "npy" else _load_npz(parts[0].data)
    if stack.ndim == 2:
        stack = stack[None]
    if stack.ndim != 3:
        raise InvalidCapture(f"depth must be a [N, H, W] stack, got shape {stack.shape}.")
    if depth_unit == "mm":
        if stack.dtype != np.uint16:
            raise InvalidCapture(f"depth_unit 'mm' needs uint16 depth, got {stack.dtype}.")
        return stack
    if stack.dtype != np.float32:
        raise InvalidCapture(f"depth_unit 'm' needs float32 depth, got {stack.dtype}.")
    return stack


def validation_message(errors: list[Any]) -> str:
    """The first few pydantic validation errors as one sentence."""
    parts = []
    for e in errors[:5]:
        loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
        parts.append(f"{loc}: {e.get('msg', 'invalid')}" if loc else str(e.get("msg")))
    return "; ".join(parts) + "."


def parse_meta(meta_json: str | bytes) -> ClassifyMeta:
    """The `meta` part as a validated ClassifyMeta; InvalidMeta says what is wrong."""
    return parse_json_part(meta_json, ClassifyMeta)


def parse_frames_meta(meta_json: str | bytes) -> SessionFrames:
    """The `meta` part of a session's frames as a validated SessionFrames."""
    return parse_json_part(meta_json, SessionFrames)


def parse_json_part(meta_json: str | bytes, schema: type[M]) -> M:
    """A JSON part as a validated `schema`; InvalidMeta says what is wrong."""
    if len(meta_json) > MAX_META_BYTES:
        raise InvalidMeta(f"meta is over {MAX_META_BYTES} bytes.")
    try:
        return schema.model_validate(json.loads(meta_json))
    except RecursionError as exc:
        raise InvalidMeta(f"meta is nested too deeply to be a {schema.__name__} object.") from exc
    except UnicodeDecodeError as exc:
        raise InvalidMeta(f"meta is not UTF-8 text: {exc.reason} at byte {exc.start}.") from exc
    except json.JSONDecodeError as exc:
        raise InvalidMeta(f"meta is not valid JSON: {exc.msg} at position {exc.pos}.") from exc
    except ValidationError as exc:
        raise InvalidMeta("meta is invalid: " + validation_message(list(exc.errors()))) from exc


def region_from_meta(region: RegionIn | None, default: Region) -> Region:
    """The request's region, its unset fields taken from the bundle's default."""
    if region is None:
        return default
    given = region.model_dump(exclude_none=True)
    values = {**default.__dict__, **given}
    return Region(**values)


def intrinsics_from_wire(i: IntrinsicsIn) -> Intrinsics:
    """The wire intrinsics (either pinhole form) as the pipeline's Intrinsics."""
    fx, fy, cx, cy = i.pinhole()
    return Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy, width=i.width, height=i.height)


def pose_matrix(pose: list[list[float]] | PoseIn, what: str) -> np.ndarray:
    """A wire pose as a 4x4 float64 matrix (a matrix passes through; `validate_capture` checks
    it). A quaternion must be of unit length within `QUATERNION_NORM_TOLERANCE`."""
    if not isinstance(pose, PoseIn):
        try:
            return np.asarray(pose, dtype=np.float64)
        except ValueError as exc:
            raise InvalidCapture(f"{what} must be a 4x4 nested list of numbers: {exc}") from exc
    q = np.asarray(pose.orientation, dtype=np.float64)
    position = np.asarray(pose.position, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not (np.isfinite(norm) and np.isfinite(position).all()):
        raise InvalidCapture(f"{what} holds a number that is not finite.")
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidCapture(
            f"{what} has a quaternion of length {norm:.4g}; a rotation needs length 1 "
            "(x, y, z, w order)."
        )
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / norm).as_matrix()  # scipy's order is x, y, z, w too
    T[:3, 3] = position
    return T


def _poses(value: Any, what: str) -> np.ndarray:
    """One pose (4, 4) or a list of them (N, 4, 4), whatever form each is in."""
    if isinstance(value, PoseIn):
        return pose_matrix(value, what)
    if value and isinstance(value[0], list) and value[0] and not isinstance(value[0][0], list):
        return pose_matrix(value, what)  # one 4x4 matrix
    matrices = [pose_matrix(v, f"{what}[{i}]") for i, v in enumerate(value)]
    if not matrices:
        return np.zeros((0, 4, 4))
    try:
        return np.stack(matrices)
    except ValueError as exc:
        raise InvalidCapture(f"{what} must hold 4x4 poses: {exc}") from exc


def capture_from_wire(meta: ClassifyMeta, parts: list[DepthPart]) -> Capture:
    """Decode and validate a whole request body."""
    return capture_from_parts(meta.intrinsics, meta.depth_unit, meta.T_world_camera,
                              meta.T_world_gripper, parts)  # fmt: skip


def capture_from_parts(
    intrinsics: IntrinsicsIn,
    depth_unit: str,
    T_world_camera: Any,
    T_world_gripper: Any,
    parts: list[DepthPart],
) -> Capture:
    """Decode and validate depth parts with their wire intrinsics and poses (a session's batch
    brings its poses, the session the rest)."""
    unit = DEPTH_UNITS[depth_unit]
    depth = decode_depth(parts, unit)
    return validate_capture(depth, intrinsics_from_wire(intrinsics),
                            _poses(T_world_camera, "T_world_camera"),
                            _poses(T_world_gripper, "T_world_gripper"))  # fmt: skip


MAX_CLOUD_POINTS = 2_000_000


def decode_points(part: DepthPart) -> np.ndarray:
    """A point cloud part (.npy (M, 3) float, ASCII/binary PLY or PCD) as (M, 3) float32 metres."""
    head = part.data[:16]
    if head.startswith(NPY_MAGIC):
        points = _load_npy(part.data, ".npy points part")
    elif head.startswith(b"ply") or head.lstrip().startswith((b"# .PCD", b"VERSION", b"FIELDS")):
        data = part.data if isinstance(part.data, bytes) else bytes(part.data)
        points = _load_with_open3d(data, ".ply" if head.startswith(b"ply") else ".pcd")
    else:
        raise UnsupportedMedia(f"points part {part.filename!r} is neither .npy, PLY nor PCD.")
    if points.ndim != 2 or points.shape[1] != 3:
        raise InvalidPointCloud(f"points must be an (M, 3) array, got shape {points.shape}.")
    if points.dtype.kind != "f":
        raise InvalidPointCloud(f"points must be floating point metres, got {points.dtype}.")
    if points.shape[0] > MAX_CLOUD_POINTS:
        raise InvalidPointCloud(f"{points.shape[0]} points is over the {MAX_CLOUD_POINTS} limit.")
    with np.errstate(over="ignore"):  # beyond float32's range becomes inf, dropped below
        points = points.astype(np.float32)
    return points[np.all(np.isfinite(points), axis=1)]


def _load_with_open3d(data: bytes, suffix: str) -> np.ndarray:
    import tempfile

    from service.open3d_lean import o3d

    with tempfile.NamedTemporaryFile(suffix=suffix) as f:
        f.write(data)
        f.flush()
        cloud = o3d.io.read_point_cloud(f.name, format=suffix[1:])
    points = np.asarray(cloud.points)
    if points.size == 0:
        raise InvalidPointCloud(f"the {suffix[1:].upper()} part holds no readable point.")
    return points
