"""What a recording keeps in memory while it is written must not grow with the frames.

Rerun: the SDK kept the manifest of every chunk until it wrote the file's footer, and
Rerun's default cut a chunk per entity every 200 ms, so memory followed the wall time of
the run; now chunks are cut by size only and there is no footer
(``rdbev_data.view._rerun``).  The Python heap is checked directly, for both writers.
"""

from __future__ import annotations

import dataclasses
import gc
import time
import tracemalloc
from collections import Counter
from pathlib import Path

import pytest

from rdbev_data.view import SINKS, open_view_source, write_view

# the recordings have no footer on purpose (rdbev_data.view._rerun)
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")


def test_rrd_chunks_follow_bytes_not_wall_time(view_dataset: Path, tmp_path: Path) -> None:
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    def slow(done: int, total: int) -> None:
        if done == 3:
            time.sleep(0.3)  # longer than Rerun's default flush tick

    out = tmp_path / "seq-a.rrd"
    write_view(view_dataset, "seq-a", out, res=2.0, progress=slow)
    chunks = Counter(chunk.entity_path for chunk in RrdReader(out).stream() if not chunk.is_static)
    assert chunks["/world/lidar/points"] == 1
    assert set(chunks.values()) == {1}


@pytest.mark.parametrize("suffix", sorted(SINKS))
def test_python_heap_flat_over_frames(view_dataset: Path, tmp_path: Path, suffix: str) -> None:
    pytest.importorskip("rerun" if suffix == ".rrd" else "foxglove")
    source = open_view_source(view_dataset, "seq-a", res=2.0)
    frame = source.read(0)
    sink = SINKS[suffix](tmp_path / f"seq-a{suffix}", source.scene)
    heap = {}
    tracemalloc.start()
    try:
        for i in range(250):
            t = frame.lidar_time_ns + i * 100_000_000
            sink.write(dataclasses.replace(frame, index=i, lidar_time_ns=t, radar_time_ns=t))
            if i + 1 in (50, 250):
                gc.collect()
                heap[i + 1] = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
        sink.close()
    # 200 frames more may not leave 1 KB a frame on the heap: a frame kept (its points
    # alone are 32 KB here) or a per-frame record would; the few hundred bytes a frame
    # that other tests' state can add to the heap meanwhile (seen once in the whole
    # suite: 230) would not
    assert heap[250] - heap[50] < 200 * 1000, heap
