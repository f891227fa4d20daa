"""Sequences and the sequence-level train/val split.

A recording is cut into sequences at time gaps (:func:`cut_sequences`); whole sequences
go to train or val (:func:`assign_splits`), so no two frames of one sequence are ever in
different splits and val never overlaps train in time.

Split file format (``split_file``): UTF-8 text, one ``sequence_id,split`` per line with
split ``train`` or ``val`` (the last comma separates, so ids may contain commas; spaces
around either part are ignored); blank lines and lines starting with ``#`` are ignored,
and a first line ``sequence_id,split`` is taken as a header.  Every sequence of the dataset
must be listed exactly once, and nothing else::

    # sequence_id,split
    drive_2024_03_01-000,train
    drive_2024_03_01-001,val
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ConfigError

__all__ = ["SPLITS", "assign_splits", "cut_sequences", "load_split_file"]

SPLITS = ("train", "val")
_SHUFFLE_TRIALS = 32
_HEADER = ("sequence_id", "split")


def cut_sequences(time_ns: np.ndarray, gap_s: float) -> list[slice]:
    """Slices of ``time_ns`` (sorted int64 ns) between gaps longer than ``gap_s``
    seconds; together they cover every index once, in order."""
    if not gap_s > 0:
        raise ConfigError(f"gap_s = {gap_s!r} must be > 0 (seconds)")
    times = np.asarray(time_ns)
    if times.ndim != 1:
        raise ConfigError(f"time_ns must be 1-D, got shape {times.shape!r}")
    if times.size == 0:
        return []
    if not np.issubdtype(times.dtype, np.integer):
        raise ConfigError(f"time_ns has dtype {times.dtype}; pass integer nanoseconds")
    dt = np.diff(times.astype(np.int64))
    backwards = np.flatnonzero(dt < 0)
    if backwards.size:
        k = int(backwards[0])
        raise ConfigError(
            f"time_ns must be sorted: index {k + 1} ({int(times[k + 1])}) is before index "
            f"{k} ({int(times[k])}); sort the frames first"
        )
    cuts = (np.flatnonzero(np.greater(dt, gap_s * 1e9)) + 1).tolist()
    bounds = [0, *cuts, int(times.size)]
    return [slice(start, stop) for start, stop in zip(bounds[:-1], bounds[1:], strict=True)]


def assign_splits(
    frame_counts: dict[str, int],
    val_fraction: float,
    seed: int,
    split_file: str | Path | None = None,
) -> dict[str, str]:
    """Sequence id -> ``"train"`` or ``"val"``.

    With ``split_file`` the file decides (see the module docstring); it must list exactly
    the sequences of ``frame_counts``.  Otherwise the val sequences are chosen so that the
    val share of frames is as close as possible to ``val_fraction``: for each of 32
    seeded shuffles of the sequences, a greedy pass puts a sequence in val whenever that
    brings the val frame count nearer the target, then single moves and swaps improve it
    while they can; the best trial wins (the first on ties).  This finds the best subset
    in nearly every case (not guaranteed: that is subset-sum) and depends only on the
    counts and ``seed``, not on dict order.  With two or more sequences and
    0 < ``val_fraction`` < 1 both splits get at least one sequence.
    """
    counts = _parse_counts(frame_counts)
    if split_file is not None:
        return _splits_from_file(counts, Path(split_file))
    if isinstance(val_fraction, bool) or not 0.0 <= val_fraction <= 1.0:
        raise ConfigError(f"val_fraction = {val_fraction!r} must be in [0, 1]")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"seed = {seed!r} must be an integer >= 0")
    ids = sorted(counts)
    if val_fraction == 0.0 or not ids:
        return dict.fromkeys(ids, "train")
    if val_fraction == 1.0:
        return dict.fromkeys(ids, "val")
    sizes = np.array([counts[i] for i in ids], dtype=np.int64)
    val = _choose_val(sizes, val_fraction * float(sizes.sum()), seed)
    return {seq: "val" if is_val else "train" for seq, is_val in zip(ids, val, strict=True)}


def _choose_val(sizes: np.ndarray, target: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    trials = []
    for _ in range(_SHUFFLE_TRIALS):
        chosen = np.zeros(sizes.size, dtype=bool)
        total = 0
        for k in rng.permutation(sizes.size).tolist():
            if abs(total + int(sizes[k]) - target) < abs(total - target):
                chosen[k] = True
                total += int(sizes[k])
        _keep_both_splits(chosen, sizes, target)
        _improve(chosen, sizes, target)
        trials.append(chosen)
    return min(trials, key=lambda chosen: abs(int(sizes[chosen].sum()) - target))


def _keep_both_splits(chosen: np.ndarray, sizes: np.ndarray, target: float) -> None:
    """With two or more sequences, move the one sequence that hurts least so that
    neither split is empty."""
    if sizes.size < 2:
        return
    total = int(sizes[chosen].sum())
    if not chosen.any():
        chosen[int(np.argmin(np.abs(total + sizes - target)))] = True
    elif chosen.all():
        chosen[int(np.argmin(np.abs(total - sizes - target)))] = False


def _improve(chosen: np.ndarray, sizes: np.ndarray, target: float) -> None:
    """Local search after the greedy pass: apply the best of all single moves (one
    sequence into or out of val, or one val sequence swapped with one train sequence)
    while it brings the val frame count strictly nearer the target, never emptying a
    split.  Each step is O(n log n) (swaps via searchsorted)."""
    for _ in range(4 * sizes.size):
        val_pos, train_pos = np.flatnonzero(chosen), np.flatnonzero(~chosen)
        total = int(sizes[val_pos].sum())
        best_error, toggle = abs(total - target), []
        for pos, sign in ((train_pos, 1), (val_pos, -1)):
            if pos.size >= 2 or (pos.size and sizes.size < 2):
                errors = np.abs(total + sign * sizes[pos] - target)
                k = int(np.argmin(errors))
                if errors[k] < best_error:
                    best_error, toggle = float(errors[k]), [int(pos[k])]
        if val_pos.size and train_pos.size:
            order = np.argsort(sizes[train_pos], kind="stable")
            train_sorted = sizes[train_pos][order]
            # the ideal train partner of val sequence v has size v + (target - total)
            at = np.searchsorted(train_sorted, sizes[val_pos] + (target - total))
            for cand in (np.clip(at - 1, 0, None), np.clip(at, None, train_sorted.size - 1)):
                errors = np.abs(total - sizes[val_pos] + train_sorted[cand] - target)
                k = int(np.argmin(errors))
                if errors[k] < best_error:
                    best_error = float(errors[k])
                    toggle = [int(val_pos[k]), int(train_pos[order[cand[k]]])]
        if not toggle:
            return
        chosen[toggle] = ~chosen[toggle]


def _parse_counts(frame_counts: dict[str, int]) -> dict[str, int]:
    for seq, n in frame_counts.items():
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"frame count of sequence {seq!r} is {n!r}; expected an integer >= 0")
    return {str(seq): int(n) for seq, n in frame_counts.items()}


def load_split_file(path: str | Path) -> dict[str, str]:
    """Read a split file (format in the module docstring): sequence id -> split."""
    return {seq: split for seq, (split, _) in _read_split_file(Path(path)).items()}


def _read_split_file(path: Path) -> dict[str, tuple[str, int]]:
    """sequence id -> (split, line number)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(
            f"{path}: split file not found; pass an existing file or omit it"
        ) from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: split file is not UTF-8 text") from None
    entries: dict[str, tuple[str, int]] = {}
    first = True
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        seq, comma, split = (part.strip() for part in line.rpartition(","))
        if first and (seq, split) == _HEADER:
            first = False
            continue
        first = False
        if not comma or not seq:
            raise ConfigError(
                f"{path}:{line_no}: {raw!r} is not 'sequence_id,split'; see the split file format"
            )
        if split not in SPLITS:
            raise ConfigError(
                f"{path}:{line_no}: split {split!r} of sequence {seq!r} must be 'train' or 'val'"
            )
        if seq in entries:
            raise ConfigError(
                f"{path}:{line_no}: sequence {seq!r} is listed again (first on line "
                f"{entries[seq][1]}); list each sequence once"
            )
        entries[seq] = (split, line_no)
    return entries


def _splits_from_file(counts: dict[str, int], path: Path) -> dict[str, str]:
    entries = _read_split_file(path)
    unknown = [(seq, line) for seq, (_, line) in entries.items() if seq not in counts]
    if unknown:
        seq, line = unknown[0]
        more = f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""
        raise ConfigError(
            f"{path}:{line}: sequence {seq!r} is not in the dataset{more}; "
            f"known sequences: {', '.join(sorted(counts)[:10])}"
            f"{' ...' if len(counts) > 10 else ''}"
        )
    missing = sorted(set(counts) - set(entries))
    if missing:
        raise ConfigError(
            f"{path}: {len(missing)} sequence(s) are not listed, e.g. {missing[:5]!r}; "
            "every sequence needs a line 'sequence_id,train' or 'sequence_id,val'"
        )
    return {seq: entries[seq][0] for seq in sorted(counts)}
