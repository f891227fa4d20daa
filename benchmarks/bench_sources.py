"""Throughput of ``datagram_batches`` against merely reading the file's bytes.

Writes ~24,000 SMS-sized datagrams (1,458 bytes) as a pcap and as MCAP ``Packet``
topics (zstd and uncompressed) into a temporary folder, then times, in this process:

- ``read``: reading the file in 16 MiB blocks (the floor: no parsing at all);
- ``batches``: ``open_log(path).datagram_batches([stream])`` over the whole file;
- for comparison, per-message paths: ``messages()`` and, for MCAP, the ``mcap`` library's
  ``iter_messages`` plus the rosbags deserializer on every message.

Prints datagrams/s and each time as a ratio to ``read``.  Run:
``python benchmarks/bench_sources.py [--datagrams N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rdbev_data.sources import LogWriter, deserialize, encode_packet_cdr, open_log

DATAGRAM_BYTES = 1458


def _best(fn: Callable[[], int], repeat: int) -> tuple[float, int]:
    best, n = float("inf"), 0
    for _ in range(repeat):
        t = time.perf_counter()
        n = fn()
        best = min(best, time.perf_counter() - t)
    return best, n


def _read(path: Path) -> int:
    n = 0
    with path.open("rb") as f:
        while block := f.read(16 << 20):
            n += len(block)
    return n


def _batches(path: Path, stream: str) -> int:
    return sum(len(b) for b in open_log(path).datagram_batches([stream]))


def _batches_scanned(path: Path, stream: str) -> Callable[[], int]:
    """Batches from a reader whose streams() scan is already done (ingest's case)."""
    reader = open_log(path)
    reader.streams()
    return lambda: sum(len(b) for b in reader.datagram_batches([stream]))


def _messages(path: Path, stream: str) -> int:
    return sum(1 for _ in open_log(path).messages([stream]))


def _mcap_library(path: Path) -> int:
    from mcap.reader import make_reader

    n = 0
    with path.open("rb") as f:
        for _, _, message in make_reader(f).iter_messages(log_time_order=True):
            payload = deserialize("ethernet_msgs/msg/Packet", message.data).payload
            n += payload.shape[0] > 0
    return n


def _write(folder: Path, n: int) -> dict[str, Path]:
    rng = np.random.default_rng(0)
    # distinct random payloads: radar cube data compresses poorly, so must these
    blob = rng.integers(0, 256, n * DATAGRAM_BYTES, np.uint8).tobytes()
    payloads = [blob[i * DATAGRAM_BYTES : (i + 1) * DATAGRAM_BYTES] for i in range(n)]
    t0 = 1_700_000_000_000_000_000
    times = [t0 + 47_600 * i for i in range(n)]  # ~21,000 datagrams/s, as the radar sends
    paths = {"pcap": folder / "radar.pcap"}
    with LogWriter(paths["pcap"], "pcap") as w:
        for i, t in enumerate(times):
            w.write_datagram(t, 55555, payloads[i])
    for compression in ("zstd", "none"):
        path = folder / f"radar-{compression}.mcap"
        paths[f"mcap-{compression}"] = path
        with LogWriter(path, "mcap", compression=compression) as w:
            w.add_stream("/radar/packets", "ethernet_msgs/msg/Packet")
            for i, t in enumerate(times):
                w.write("/radar/packets", t, encode_packet_cdr(payloads[i], t))
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datagrams", type=int, default=24_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        paths = _write(Path(tmp), args.datagrams)
        for path in paths.values():  # compile / warm the caches outside the timings
            stream = "udp:55555" if path.suffix == ".pcap" else "/radar/packets"
            _batches(path, stream)
        print(f"{args.datagrams} datagrams of {DATAGRAM_BYTES} bytes, best of {args.repeat}")
        print(f"{'file':<12} {'path':<22} {'MB':>6} {'s':>8} {'datagrams/s':>12} {'x read':>8}")
        for key, path in paths.items():
            stream = "udp:55555" if key == "pcap" else "/radar/packets"
            size_mb = path.stat().st_size / 1e6
            t_read, _ = _best(lambda p=path: _read(p), args.repeat)
            rows = [
                ("read bytes", t_read, args.datagrams),
                ("open+scan+batches", *_best(lambda p=path, s=stream: _batches(p, s), args.repeat)),
                ("batches (scanned)", *_best(_batches_scanned(path, stream), args.repeat)),
                ("messages()", *_best(lambda p=path, s=stream: _messages(p, s), args.repeat)),
            ]
            if key.startswith("mcap"):
                rows.append(("mcap lib + deserialize", *_best(lambda p=path: _mcap_library(p), 1)))
            for label, t, n in rows:
                assert n == args.datagrams, (label, n)
                print(
                    f"{key:<12} {label:<22} {size_mb:6.1f} {t:8.4f} {n / t:12,.0f} {t / t_read:8.1f}"
                )


if __name__ == "__main__":
    main()
