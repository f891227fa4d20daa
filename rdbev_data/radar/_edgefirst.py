"""``edgefirst_msgs/msg/RadarCube``: already-assembled cubes in bags and MCAP files.

Read and written by offset (plain CDR: 4-byte encapsulation header, fields aligned
to their size relative to the end of it), which is simple and fast.  The cube is
stored with a layout label per dimension; complex cubes double the last dimension
(real, imaginary).  :func:`decode_radar_cube_msg` transposes any layout with RANGE
and DOPPLER (and optionally SEQUENCE = chirp type, RXCHANNEL) to rdbev's
(chirp, rx, range, doppler, 2).

The team's definition (:data:`RADAR_CUBE_MSGDEF`) has ``uint32 frame_id`` after
``timestamp``; messages of the upstream EdgeFirst schema, which lacks that field,
are recognised by their framing and decoded with frame counter 0.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

import numpy as np

from ..errors import DecodeError
from ..records import BinProperties, CubeFrame
from ._cube import cube_of
from ._headers import EncodeError

__all__ = [
    "RADAR_CUBE_MSGDEF",
    "RADAR_CUBE_MSGTYPE",
    "RadarCubeDim",
    "decode_radar_cube_msg",
    "encode_radar_cube_msg",
]

RADAR_CUBE_MSGTYPE = "edgefirst_msgs/msg/RadarCube"
RADAR_CUBE_MSGDEF = """\
std_msgs/Header header
uint64 timestamp
uint32 frame_id
uint8[] layout
uint16[] shape
float32[] scales
int16[] cube
bool is_complex
"""


class RadarCubeDim(enum.IntEnum):
    """Layout labels of RadarCube dimensions."""

    UNDEFINED = 0
    RANGE = 1
    DOPPLER = 2
    AZIMUTH = 3
    ELEVATION = 4
    RXCHANNEL = 5
    SEQUENCE = 6


PROVENANCE_MSG = "radar-cube-msg"
PROVENANCE_MSG_REAL = "radar-cube-msg-real"  # is_complex false: imaginary parts are 0
_OUT_ORDER = (
    RadarCubeDim.SEQUENCE,
    RadarCubeDim.RXCHANNEL,
    RadarCubeDim.RANGE,
    RadarCubeDim.DOPPLER,
)


@dataclass
class _Fields:
    stamp_ns: int
    timestamp: int
    frame_id: int
    layout: list[int]
    shape: list[int]
    scales: np.ndarray
    cube: np.ndarray
    is_complex: bool


class _Reader:
    def __init__(self, buf: bytes, little: bool) -> None:
        self.buf = buf
        self.pos = 4
        self.end = "<" if little else ">"

    def align(self, size: int) -> None:
        self.pos += -(self.pos - 4) % size

    def take(self, size: int, field: str) -> int:
        at = self.pos
        if at + size > len(self.buf):
            raise DecodeError(
                f"RadarCube CDR of {len(self.buf)} bytes ends at byte {at} while reading field {field!r}"
            )
        self.pos += size
        return at

    def scalar(self, fmt: str, field: str) -> int:
        size = struct.calcsize(fmt)
        self.align(size)
        return int(struct.unpack_from(self.end + fmt, self.buf, self.take(size, field))[0])

    def array(self, dtype: str, field: str) -> np.ndarray:
        count = self.scalar("I", field)
        dt = np.dtype(self.end + dtype)
        self.align(dt.itemsize)
        at = self.take(count * dt.itemsize, field)
        return np.frombuffer(self.buf, dtype=dt, count=count, offset=at)


def _read_fields(buf: bytes, little: bool, with_frame_id: bool) -> _Fields:
    r = _Reader(buf, little)
    sec = r.scalar("i", "header.stamp.sec")
    nanosec = r.scalar("I", "header.stamp.nanosec")
    name_len = r.scalar("I", "header.frame_id")
    r.take(name_len, "header.frame_id")
    timestamp = r.scalar("Q", "timestamp")
    frame_id = r.scalar("I", "frame_id") if with_frame_id else 0
    layout = r.array("u1", "layout").tolist()
    shape = r.array("u2", "shape").tolist()
    scales = r.array("f4", "scales")
    cube = r.array("i2", "cube")
    is_complex = r.scalar("B", "is_complex")
    if not len(buf) - 3 <= r.pos <= len(buf):
        raise DecodeError(f"RadarCube CDR has {len(buf) - r.pos} bytes after field 'is_complex'")
    if is_complex > 1:
        raise DecodeError(f"RadarCube field 'is_complex' is {is_complex!r}, not a bool")
    return _Fields(
        sec * 10**9 + nanosec, timestamp, frame_id, layout, shape, scales, cube, bool(is_complex)
    )


def decode_radar_cube_msg(cdr: bytes | bytearray | memoryview, time_ns: int) -> CubeFrame:
    """Decode RadarCube CDR bytes to a :class:`CubeFrame` received at ``time_ns``.

    ``frame_id`` -> frame_counter, ``timestamp`` -> sensor_time, header stamp ->
    header_stamp_ns; scales of RANGE and DOPPLER -> bin_properties.  Raises
    :class:`DecodeError` naming the field on truncated CDR, unknown or repeated layout
    labels, a beamformed (AZIMUTH/ELEVATION > 1) cube or a shape/size mismatch.
    """
    buf = bytes(cdr)
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise DecodeError(
            f"RadarCube CDR starts with {buf[:4].hex()!r}; expected encapsulation 00 01 (or 00 00) 00 00"
        )
    little = buf[1] == 1
    try:
        fields = _read_fields(buf, little, with_frame_id=True)
    except DecodeError as first:
        try:
            fields = _read_fields(buf, little, with_frame_id=False)
        except DecodeError:
            raise first from None
    return _to_frame(fields, time_ns)


def _to_frame(f: _Fields, time_ns: int) -> CubeFrame:
    known = {int(d) for d in RadarCubeDim}
    for i, code in enumerate(f.layout):
        if code not in known:
            raise DecodeError(
                f"RadarCube field 'layout' has unknown label {code!r} at dimension {i}; "
                f"known: {', '.join(f'{d.value} {d.name}' for d in RadarCubeDim)}"
            )
    if len(f.shape) != len(f.layout):
        raise DecodeError(
            f"RadarCube field 'shape' has {len(f.shape)} entries but 'layout' has {len(f.layout)}"
        )
    dims = list(f.shape)
    n = int(np.prod(dims, dtype=np.int64)) if dims else 0
    if f.is_complex:
        if n == f.cube.size and dims and dims[-1] % 2 == 0:
            dims[-1] //= 2  # the last dimension is doubled: (real, imaginary) pairs
        elif 2 * n != f.cube.size:
            raise DecodeError(
                f"RadarCube field 'cube' has {f.cube.size} values but complex 'shape' {f.shape!r} "
                f"needs {n} (last dimension doubled)"
            )
    elif n != f.cube.size:
        raise DecodeError(
            f"RadarCube field 'cube' has {f.cube.size} values but 'shape' {f.shape!r} needs {n}"
        )
    axes: dict[int, int] = {}
    for i, code in enumerate(f.layout):
        if code in _OUT_ORDER:
            if code in axes:
                raise DecodeError(
                    f"RadarCube field 'layout' {f.layout!r} repeats {RadarCubeDim(code).name}"
                )
            axes[code] = i
        elif dims[i] != 1:
            raise DecodeError(
                f"RadarCube field 'layout' {f.layout!r} has {RadarCubeDim(code).name} of size {dims[i]}; "
                "rdbev needs pre-beamforming cubes (RANGE, DOPPLER, RXCHANNEL, SEQUENCE)"
            )
    for needed in (RadarCubeDim.RANGE, RadarCubeDim.DOPPLER):
        if needed not in axes:
            raise DecodeError(
                f"RadarCube field 'layout' {f.layout!r} has no {needed.name} dimension"
            )
    arr = f.cube.reshape(dims + [2] if f.is_complex else dims)
    index = tuple(slice(None) if f.layout[i] in _OUT_ORDER else 0 for i in range(len(dims)))
    arr = arr[index]  # drop the size-1 other dimensions
    kept = [code for code in f.layout if code in _OUT_ORDER]
    for code in _OUT_ORDER:
        if code not in kept:
            arr = arr[np.newaxis]
            kept.insert(0, code)
    perm = [kept.index(code) for code in _OUT_ORDER]
    if f.is_complex:
        cube = np.ascontiguousarray(arr.transpose(*perm, len(perm)), dtype=np.int16)
    else:
        cube = np.zeros(tuple(arr.shape[p] for p in perm) + (2,), dtype=np.int16)
        cube[..., 0] = arr.transpose(*perm)
    props = None
    if f.scales.size == len(f.layout):
        speed = float(f.scales[axes[RadarCubeDim.DOPPLER]])
        props = BinProperties(
            speed_per_bin_mps=speed,
            range_per_bin_m=float(f.scales[axes[RadarCubeDim.RANGE]]),
            bins_per_speed=1.0 / speed if speed else 0.0,
        )
    return CubeFrame(
        cube=cube,
        frame_counter=f.frame_id,
        sensor_time=f.timestamp,
        time_ns=int(time_ns),
        bin_properties=props,
        header_stamp_ns=f.stamp_ns,
        provenance=PROVENANCE_MSG if f.is_complex else PROVENANCE_MSG_REAL,
    )


class _Writer:
    def __init__(self) -> None:
        self.parts: list[bytes] = [b"\x00\x01\x00\x00"]
        self.pos = 0  # relative to the end of the encapsulation header

    def _put(self, data: bytes, align: int) -> None:
        pad = -self.pos % align
        if pad:
            self.parts.append(bytes(pad))
        self.parts.append(data)
        self.pos += pad + len(data)

    def scalar(self, fmt: str, value: int | float) -> None:
        self._put(struct.pack("<" + fmt, value), struct.calcsize(fmt))

    def array(self, values: np.ndarray, dtype: str) -> None:
        arr = np.ascontiguousarray(values, dtype="<" + dtype)
        self.scalar("I", arr.size)
        self._put(arr.tobytes(), arr.dtype.itemsize)


def encode_radar_cube_msg(frame: CubeFrame, *, frame_id: str = "radar") -> bytes:
    """CDR (little-endian) of a RadarCube holding ``frame``: layout [SEQUENCE,
    RXCHANNEL, RANGE, DOPPLER], complex, scales [1, 1, range per bin, speed per bin]
    (all 1 without bin properties).  The header stamp is ``header_stamp_ns``, or
    ``time_ns`` when that is -1; ``frame_id`` is the header's frame name."""
    cube = cube_of(frame)
    n_chirp, n_rx, n_range, n_doppler, _ = cube.shape
    for name, value in (
        ("chirp", n_chirp),
        ("rx", n_rx),
        ("range", n_range),
        ("2 x doppler", 2 * n_doppler),
    ):
        if value > 0xFFFF:
            raise EncodeError(f"RadarCube shape entry {name} = {value!r} exceeds uint16")
    if not 0 <= frame.frame_counter <= 0xFFFFFFFF:
        raise EncodeError(
            f"frame_counter {frame.frame_counter!r} does not fit RadarCube uint32 frame_id"
        )
    if not 0 <= frame.sensor_time < 2**64:
        raise EncodeError(
            f"sensor_time {frame.sensor_time!r} does not fit RadarCube uint64 timestamp"
        )
    stamp = frame.header_stamp_ns if frame.header_stamp_ns >= 0 else frame.time_ns
    sec, nanosec = divmod(int(stamp), 10**9)
    if not -(2**31) <= sec < 2**31:
        raise EncodeError(
            f"header stamp {stamp!r} ns does not fit builtin_interfaces/Time (int32 seconds)"
        )
    props = frame.bin_properties
    scales = [1.0, 1.0, 1.0, 1.0]
    if props is not None:
        scales = [1.0, 1.0, props.range_per_bin_m, props.speed_per_bin_mps]
    name_bytes = frame_id.encode() + b"\x00"
    w = _Writer()
    w.scalar("i", sec)
    w.scalar("I", nanosec)
    w.scalar("I", len(name_bytes))
    w._put(name_bytes, 1)
    w.scalar("Q", frame.sensor_time)
    w.scalar("I", frame.frame_counter)
    w.array(np.array([int(d) for d in _OUT_ORDER]), "u1")
    w.array(np.array([n_chirp, n_rx, n_range, 2 * n_doppler]), "u2")
    w.array(np.array(scales), "f4")
    w.array(cube.reshape(-1), "i2")
    w.scalar("B", 1)
    return b"".join(w.parts)
