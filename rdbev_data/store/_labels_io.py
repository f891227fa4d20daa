"""Writing label grids into a dataset: :func:`write_labels`.

Labels of one sequence at one resolution are written under
``sequences/<id>/labels/.tmp-<res>-<pid>`` and renamed to ``labels/<res>`` once all
frames are in, so readers see complete label sets only; attributes known only after
the last frame (statistics) join the record before that rename.  Different sequences
can be labelled by different processes at once.  Call :func:`consolidate` after a labelling
run so remote readers (which use the consolidated metadata) see the new labels.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.storage import LocalStore

from .. import __version__
from ..errors import DatasetError, LabelError
from ._appender import ShardAppender
from ._fsops import (
    mark_owner,
    names_path,
    publish,
    read_node_attrs,
    remove_dead_leftovers,
    remove_tree,
)
from ._layout import (
    LABEL_ARRAY,
    LABELS,
    LIMITS,
    SEQUENCES,
    parse_label_key,
    parse_sequence_id,
    temp_name,
)
from ._records import plain_json
from ._remote import local_path
from ._schemas import schema_problems
from ._writer import create_array

__all__ = ["MAX_LABEL_STATE", "write_labels"]

MAX_LABEL_STATE = 3


def write_labels(
    location: str | Path,
    seq_id: str,
    res_key: str,
    states: Iterable[np.ndarray],
    attrs: dict[str, Any],
    overwrite: bool = False,
    *,
    finish: Callable[[], dict[str, Any]] | None = None,
) -> None:
    """Write the label states of sequence ``seq_id`` at resolution ``res_key``.

    ``states`` yields one uint8 (H, W) grid per frame of the sequence, values 0..3;
    ``attrs`` is the label record: it must hold ``grid`` (``GridSpec.to_dict()``, whose
    height and width give H and W and whose ``res_m`` formats to ``res_key``), and
    should hold ``label_config`` and ``stats``.  The store adds ``res``, ``n_frames``,
    ``toolkit_version`` (unless given) and ``complete: true``.  ``finish``, when given,
    is called once every frame is written; the attributes it returns (such as
    ``{"stats": ...}`` gathered while ``states`` was consumed) join the record before
    the group is published, so they land with the labels or not at all.  Existing
    complete labels are a :class:`LabelError` unless ``overwrite``.
    """
    root = local_path(location, "write labels into")
    parse_sequence_id(seq_id)
    key = parse_label_key(res_key, strict=True)
    seq_dir = root / SEQUENCES / seq_id
    seq_attrs = read_node_attrs(seq_dir)
    if seq_attrs is None or seq_attrs.get("complete") is not True:
        raise DatasetError(
            f"{root}: no complete sequence {seq_id!r} to label; check the id and the dataset"
        )
    n_frames = seq_attrs.get("n_frames")
    if not isinstance(n_frames, int) or not 0 < n_frames <= LIMITS.frames_per_sequence:
        raise DatasetError(f"{seq_dir}: n_frames {n_frames!r} in the sequence record is invalid")
    where = f"labels {key!r} of sequence {seq_id!r}"
    record = _label_record(attrs, key, n_frames, where=where)
    height, width = record["grid"]["height"], record["grid"]["width"]
    labels_dir = seq_dir / LABELS
    final = labels_dir / key
    existing = read_node_attrs(final)
    if existing is not None and existing.get("complete") is True and not overwrite:
        raise LabelError(
            f"labels at resolution {key!r} already exist for sequence {seq_id!r}; pass "
            "overwrite=True (rdbev labels --overwrite) to replace them"
        )
    store = LocalStore(root)
    zarr.open_group(store, path=f"{SEQUENCES}/{seq_id}/{LABELS}", mode="a", zarr_format=3)
    remove_dead_leftovers(labels_dir, key)
    tmp = labels_dir / temp_name(key)
    remove_tree(tmp)
    try:
        with names_path(tmp):
            group = zarr.open_group(
                store, path=tmp.relative_to(root).as_posix(), mode="w", zarr_format=3
            )
            mark_owner(tmp)
            array = create_array(group, LABEL_ARRAY, n_frames, (height, width))
        appender = ShardAppender(array, LABEL_ARRAY.chunks_and_shards((height, width))[1][0])
        for i, state in enumerate(states):
            if i >= n_frames:
                raise LabelError(
                    f"labels {key!r} of sequence {seq_id!r}: more than {n_frames} frames given"
                )
            appender.extend(
                _check_state(state, (height, width), f"labels {key!r} of {seq_id!r} frame {i}")[
                    None
                ]
            )
        if appender.rows != n_frames:
            raise LabelError(
                f"labels {key!r} of sequence {seq_id!r}: {appender.rows} frames given, the sequence has {n_frames}"
            )
        appender.close()
        if finish is not None:
            record = _label_record({**attrs, **finish()}, key, n_frames, where=where)
        with names_path(tmp / "zarr.json"):
            group.update_attributes(record)
        publish(tmp, final, replace=True)
    except BaseException:
        remove_tree(tmp)
        raise


def _label_record(attrs: Any, key: str, n_frames: int, where: str) -> dict[str, Any]:
    if not isinstance(attrs, dict):
        raise LabelError(f"{where}: attrs must be a dict, got {type(attrs).__name__}")
    try:
        record = plain_json(attrs, "label attrs")
    except DatasetError as exc:
        raise LabelError(f"{where}: {exc}") from None
    record.setdefault("toolkit_version", __version__)
    record.update(res=key, n_frames=n_frames, complete=True)
    problems = schema_problems(record, "labels", where)
    if problems:
        raise LabelError("; ".join(problems[:5]))
    res_m = record["grid"]["res_m"]
    if parse_label_key(res_m) != key:
        raise LabelError(f"{where}: grid res_m {res_m!r} does not match the resolution key {key!r}")
    return record


def _check_state(state: Any, shape: tuple[int, int], where: str) -> np.ndarray:
    if not isinstance(state, np.ndarray) or state.dtype != np.uint8:
        kind = state.dtype if isinstance(state, np.ndarray) else type(state).__name__
        raise LabelError(f"{where}: state must be a uint8 array, got {kind}")
    if state.shape != shape:
        raise LabelError(f"{where}: state shape {state.shape!r} differs from the grid's {shape!r}")
    if state.size and int(state.max()) > MAX_LABEL_STATE:
        raise LabelError(f"{where}: state value {int(state.max())} is not a label state (0..3)")
    return state
