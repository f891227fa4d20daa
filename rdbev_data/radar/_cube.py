"""From the raw cube bytes of one frame to the (chirp, rx, range, doppler, 2) array."""

from __future__ import annotations

import numpy as np

from ..records import CubeFrame
from ._headers import CubeHeader, EncodeError

__all__ = [
    "MISSING_VALUE",
    "PROVENANCE_FALLBACK",
    "PROVENANCE_STRIDES",
    "cube_of",
    "decode_cube_bytes",
    "missing_elements",
    "strides_consistent",
    "wire_layout",
]

MISSING_VALUE = 32767  # fill of never-received elements, real and imaginary
PROVENANCE_STRIDES = "strides"
PROVENANCE_FALLBACK = "fallback-order"


def cube_of(frame: CubeFrame) -> np.ndarray:
    """``frame.cube``, checked before it is encoded: int16 (chirp, rx, range, doppler, 2)."""
    cube = frame.cube
    if (
        not isinstance(cube, np.ndarray)
        or cube.ndim != 5
        or cube.shape[4] != 2
        or cube.dtype != np.int16
    ):
        got = (type(cube).__name__, getattr(cube, "shape", None), getattr(cube, "dtype", None))
        raise EncodeError(f"frame.cube is {got!r}; expected int16 (chirp, rx, range, doppler, 2)")
    return cube


def _axes(h: CubeHeader) -> tuple[tuple[int, int, int, int], tuple[int, int, int, int]]:
    """Shape and byte strides in output order (chirp, rx, range, doppler); the stride
    of a size-1 axis is 0 (it is never stepped)."""
    shape = (h.n_chirp, h.n_rx, h.n_range, h.n_doppler)
    given = (h.chirp_stride, h.rx_stride, h.range_stride, h.doppler_stride)
    strides = tuple(s if n > 1 else 0 for n, s in zip(shape, given, strict=True))
    return shape, strides  # type: ignore[return-value]


def strides_consistent(h: CubeHeader) -> bool:
    """True when the header's strides and element offsets lay the volume out densely:
    element offsets {0, 2} of a 4-byte element, and the axes of size > 1, sorted by
    stride, step by exactly the size of everything inside them."""
    if h.element_size != 4 or sorted((h.imag_offset, h.real_offset)) != [0, 2]:
        return False
    shape, strides = _axes(h)
    expected = h.element_size
    for stride, n in sorted((s, n) for n, s in zip(shape, strides, strict=True) if n > 1):
        if stride != expected:
            return False
        expected *= n
    return True


def _views(
    buf: np.ndarray, h: CubeHeader, dtype: np.dtype, consistent: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(real, imag) views of ``buf`` in output order, elements of ``dtype``."""
    if consistent:
        shape, strides = _axes(h)
        real = np.ndarray(shape, dtype=dtype, buffer=buf, offset=h.real_offset, strides=strides)
        imag = np.ndarray(shape, dtype=dtype, buffer=buf, offset=h.imag_offset, strides=strides)
        return real, imag
    wire = buf[: h.volume_bytes].view(dtype).reshape(h.n_chirp, h.n_range, h.n_rx, h.n_doppler, 2)
    wire = wire.transpose(
        0, 2, 1, 3, 4
    )  # [chirp, range, rx, doppler] -> [chirp, rx, range, doppler]
    return wire[..., 1], wire[..., 0]  # imaginary first on the wire


def decode_cube_bytes(
    raw: np.ndarray, h: CubeHeader, *, little_endian: bool
) -> tuple[np.ndarray, str]:
    """Decode ``raw`` (uint8, at least ``h.volume_bytes``) to int16 (C, rx, R, D, 2),
    last axis (real, imag).  Returns the cube and its provenance: ``"strides"`` when
    the header's strides were used, ``"fallback-order"`` when they were inconsistent
    and the known firmware order [chirp, range, rx, doppler], imaginary first, was."""
    consistent = strides_consistent(h)
    real, imag = _views(raw, h, np.dtype("<i2" if little_endian else ">i2"), consistent)
    cube = np.empty(real.shape + (2,), dtype=np.int16)
    cube[..., 0] = real
    cube[..., 1] = imag
    return cube, PROVENANCE_STRIDES if consistent else PROVENANCE_FALLBACK


def missing_elements(missing_bytes: np.ndarray, h: CubeHeader) -> np.ndarray:
    """bool (C, rx, R, D): elements with any byte missing.  ``missing_bytes`` uint8
    (volume,) is nonzero where a byte never arrived; decoded like the cube itself."""
    real, imag = _views(missing_bytes, h, np.dtype(np.uint16), strides_consistent(h))
    return (real != 0) | (imag != 0)


def wire_layout(h: CubeHeader) -> tuple[np.ndarray, np.ndarray, int, int, str]:
    """How wire elements map to the cube, for :func:`._kernels.decode_pieces`.

    Returns the wire axis sizes (outermost first), each axis' element stride in the
    output (C, rx, R, D), the real and imaginary byte offsets and the provenance, for
    the header's strides when consistent, else for the known firmware order.
    """
    shape, strides = _axes(h)
    out_strides = (h.n_rx * h.n_range * h.n_doppler, h.n_range * h.n_doppler, h.n_doppler, 1)
    if strides_consistent(h):
        # outermost first; size-1 axes (stride 0) go outside everything
        order = sorted(range(4), key=lambda a: -strides[a] if shape[a] > 1 else -(2**62))
        real, imag, provenance = h.real_offset, h.imag_offset, PROVENANCE_STRIDES
    else:
        order = [0, 2, 1, 3]  # chirp, range, rx, doppler
        real, imag, provenance = 2, 0, PROVENANCE_FALLBACK
    dims = np.array([shape[a] for a in order], dtype=np.int64)
    wire_strides = np.array([out_strides[a] for a in order], dtype=np.int64)
    return dims, wire_strides, real, imag, provenance
