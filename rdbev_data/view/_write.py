"""``write_view``: a sequence of a dataset into a Rerun or Foxglove recording.

The output's suffix picks the writer (:data:`SINKS`).  Frames stream from the dataset
to the writer one at a time.  The recording is written under a temporary name beside
the output and renamed into place when complete, so an interrupted or failed run leaves
any earlier file at that path as it was.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import os
import subprocess
import sys
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from ._errors import ViewError
from ._foxglove import FoxgloveSink
from ._frames import ViewFrame, open_view_source
from ._rerun import RerunSink
from ._scene import ViewScene

__all__ = ["SINKS", "ViewReport", "ViewSink", "spawn_viewer", "viewer_command", "write_view"]


class ViewSink(Protocol):
    """A recording writer: built on a path and the scene, fed frames in order."""

    def __init__(self, path: Path, scene: ViewScene) -> None: ...
    def write(self, frame: ViewFrame) -> None: ...
    def close(self) -> dict[str, int]: ...
    def abort(self) -> None: ...


SINKS: dict[str, Callable[[Path, ViewScene], ViewSink]] = {
    ".rrd": RerunSink,
    ".mcap": FoxgloveSink,
}
"""Output suffix -> writer: ``.rrd`` Rerun, ``.mcap`` Foxglove."""


@dataclass(frozen=True)
class ViewReport:
    """What a view wrote: the file, the frames and the messages per entity or topic."""

    path: str
    format: str
    dataset: str
    sequence_id: str
    split: str
    frames: int
    first_frame: int
    last_frame: int
    labels: bool
    predictions: tuple[str, ...]
    range_azimuth: bool
    point_colours: str
    messages: dict[str, int] = field(default_factory=dict)
    size_bytes: int = 0
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON values; ``sequence_id`` is spelt ``sequence``."""
        return {
            "sequence" if name == "sequence_id" else name: (
                list(value) if isinstance(value, tuple) else value
            )
            for name, value in dataclasses.asdict(self).items()
        }


def parse_output(output: str | Path) -> tuple[Path, str]:
    """The output path and its suffix, checked against :data:`SINKS`."""
    text = str(output).removeprefix("file://")
    if "://" in text:
        raise ViewError(f"-o {output}: recordings are written to a local path")
    path = Path(text)
    suffix = path.suffix.lower()
    if suffix not in SINKS:
        raise ViewError(
            f"-o {output}: the output must end in {' or '.join(SINKS)} "
            "(Rerun recording or Foxglove MCAP)"
        )
    if path.is_dir():
        raise ViewError(f"-o {output} is a folder; give a file name ending in {suffix}")
    return path, suffix


def write_view(
    dataset: str | Path | Any,
    sequence_id: str,
    output: str | Path,
    *,
    frames: str | None = None,
    res: float = 0.5,
    preds: Sequence[str | Path] = (),
    rx: int | None = None,
    point_colours: str = "state",
    beamform: bool = True,
    storage_options: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ViewReport:
    """Write frames ``frames`` ("A:B", default all) of ``sequence_id`` to ``output``
    (``.rrd`` or ``.mcap``); ``progress(done, total)`` is called after each frame.

    See :func:`open_view_source` for what is shown and checked."""
    path, suffix = parse_output(output)
    source = open_view_source(
        dataset,
        sequence_id,
        frames=frames,
        res=res,
        preds=preds,
        rx=rx,
        point_colours=point_colours,
        beamform=beamform,
        storage_options=storage_options,
    )
    scene = source.scene
    if not path.parent.is_dir():
        raise ViewError(f"-o {output}: the folder {path.parent} does not exist")
    temp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:8]}{suffix}")
    try:
        # the writers' own errors on an unwritable folder do not name the output
        temp.touch()
    except OSError as exc:
        raise ViewError(f"-o {output}: cannot write in {path.parent} ({exc.strerror})") from None
    try:
        sink = SINKS[suffix](temp, scene)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    try:
        for done, frame in enumerate(source, start=1):
            sink.write(frame)
            if progress is not None:
                progress(done, len(source))
        messages = sink.close()
    except BaseException:
        with contextlib.suppress(Exception):
            sink.abort()
        temp.unlink(missing_ok=True)
        raise
    os.replace(temp, path)
    return ViewReport(
        path=str(path),
        format="rerun" if suffix == ".rrd" else "foxglove-mcap",
        dataset=scene.dataset,
        sequence_id=scene.sequence_id,
        split=scene.split,
        frames=len(scene.frames),
        first_frame=scene.frames[0],
        last_frame=scene.frames[-1],
        labels=scene.labels,
        predictions=scene.prediction_names,
        range_azimuth=scene.azimuth_deg is not None,
        point_colours=scene.point_colours,
        messages=messages,
        size_bytes=path.stat().st_size,
        notes=source.notes,
    )


def viewer_command(path: str | Path) -> list[str]:
    """The command that opens ``path`` in the Rerun viewer shipped with rerun-sdk."""
    if Path(path).suffix.lower() != ".rrd":
        raise ViewError(f"{path}: --spawn opens .rrd recordings; open .mcap files in Foxglove")
    if importlib.util.find_spec("rerun_cli") is None:
        raise ViewError(
            "--spawn needs the Rerun viewer (rerun-sdk, in the view extra): "
            "pip install 'rdbev-data[view]'"
        )
    return [sys.executable, "-m", "rerun_cli", str(path)]


def spawn_viewer(path: str | Path) -> subprocess.Popen[bytes]:
    """Start the Rerun viewer on ``path`` in its own session (it outlives this process)."""
    return subprocess.Popen(viewer_command(path), start_new_session=True)
