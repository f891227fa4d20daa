"""cut_sequences, assign_splits and split files."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rdbev_data.errors import ConfigError
from rdbev_data.split import assign_splits, cut_sequences, load_split_file

S = 1_000_000_000


def test_cut_at_gaps_longer_than_gap_s() -> None:
    times = np.array([0, 1, 2, 4, 5, 9, 9]) * S
    assert cut_sequences(times, 1.5) == [slice(0, 3), slice(3, 5), slice(5, 7)]
    assert cut_sequences(times, 2.0) == [slice(0, 5), slice(5, 7)]  # a gap of exactly 2 s stays
    assert cut_sequences(times, 10.0) == [slice(0, 7)]
    assert cut_sequences(np.array([], dtype=np.int64), 1.0) == []
    assert cut_sequences(np.array([7]), 1.0) == [slice(0, 1)]


@pytest.mark.parametrize(
    ("times", "gap_s", "match"),
    [
        (
            np.array([0, 2, 1]),
            1.0,
            r"time_ns must be sorted: index 2 \(1\) is before index 1 \(2\)",
        ),
        (np.array([0, 1]), 0.0, "gap_s = 0.0 must be > 0"),
        (np.array([0, 1]), float("nan"), "gap_s = nan must be > 0"),
        (np.array([0.0, 1.0]), 1.0, "time_ns has dtype float64"),
        (np.zeros((2, 2), np.int64), 1.0, "time_ns must be 1-D"),
    ],
)
def test_cut_errors(times: np.ndarray, gap_s: float, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        cut_sequences(times, gap_s)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 10 * S), max_size=40), st.floats(0.01, 5.0))
def test_cut_slices_cover_everything_in_order(values: list[int], gap_s: float) -> None:
    times = np.sort(np.array(values, dtype=np.int64))
    slices = cut_sequences(times, gap_s)
    covered = [i for sl in slices for i in range(sl.start, sl.stop)]
    assert covered == list(range(times.size))
    for sl in slices:
        assert sl.stop > sl.start
        assert np.all(np.diff(times[sl]) <= gap_s * 1e9)
    for a, b in itertools.pairwise(slices):
        assert times[b.start] - times[a.stop - 1] > gap_s * 1e9


def _val_fraction(counts: dict[str, int], splits: dict[str, str]) -> float:
    return sum(n for seq, n in counts.items() if splits[seq] == "val") / sum(counts.values())


def test_assign_splits_is_deterministic_and_close_to_target() -> None:
    rng = np.random.default_rng(0)
    counts = {
        f"log{i:02d}-{j:03d}": int(rng.integers(50, 2000)) for i in range(8) for j in range(5)
    }
    splits = assign_splits(counts, 0.3, seed=7)
    assert set(splits) == set(counts) and set(splits.values()) == {"train", "val"}
    assert abs(_val_fraction(counts, splits) - 0.3) < 0.001
    assert assign_splits(dict(reversed(list(counts.items()))), 0.3, seed=7) == splits
    assert assign_splits(counts, 0.3, seed=7) == splits
    others = [assign_splits(counts, 0.3, seed=s) for s in range(8, 12)]
    assert any(o != splits for o in others)  # the seed matters


def test_best_subset_on_small_cases() -> None:
    """Against brute force on 200 small random cases; pinned: all but one optimal
    (greedy + local search is a heuristic for subset-sum)."""
    rng = np.random.default_rng(5)
    worse = 0
    for case in range(200):
        sizes = rng.integers(1, 500, int(rng.integers(2, 9))).tolist()
        fraction = float(rng.uniform(0.1, 0.9))
        counts = {f"s{i}": n for i, n in enumerate(sizes)}
        splits = assign_splits(counts, fraction, seed=case)
        target = fraction * sum(sizes)
        error = abs(sum(n for s, n in counts.items() if splits[s] == "val") - target)
        best = min(
            abs(sum(c) - target)
            for m in range(1, len(sizes))
            for c in itertools.combinations(sizes, m)
        )
        worse += error > best + 1e-9
    assert worse <= 1


def test_both_splits_get_a_sequence() -> None:
    assert assign_splits({"a": 1000, "b": 10}, 0.01, seed=0) == {"a": "train", "b": "val"}
    assert assign_splits({"a": 1000, "b": 10}, 0.99, seed=0) == {"a": "val", "b": "train"}
    assert assign_splits({"a": 5, "b": 5, "c": 5}, 0.001, seed=0)  # val is one sequence
    assert list(assign_splits({"a": 5, "b": 5, "c": 5}, 0.001, seed=0).values()).count("val") == 1


def test_edge_fractions_and_sizes() -> None:
    counts = {"a": 3, "b": 4}
    assert assign_splits(counts, 0.0, seed=0) == {"a": "train", "b": "train"}
    assert assign_splits(counts, 1.0, seed=0) == {"a": "val", "b": "val"}
    assert assign_splits({}, 0.3, seed=0) == {}
    assert assign_splits({"only": 10}, 0.3, seed=0) == {"only": "train"}
    assert assign_splits({"only": 10}, 0.7, seed=0) == {"only": "val"}
    assert set(assign_splits({"a": 0, "b": 0}, 0.5, seed=0).values()) == {"train", "val"}


@pytest.mark.parametrize(
    ("counts", "fraction", "seed", "match"),
    [
        ({"a": -1}, 0.3, 0, "frame count of sequence 'a' is -1"),
        ({"a": 1.5}, 0.3, 0, "frame count of sequence 'a' is 1.5"),
        ({"a": 1}, 1.5, 0, "val_fraction = 1.5 must be in"),
        ({"a": 1}, -0.1, 0, r"val_fraction = -0.1 must be in \[0, 1\]"),
        ({"a": 1}, 0.3, -2, "seed = -2 must be an integer >= 0"),
        ({"a": 1}, 0.3, "x", "seed = 'x' must be an integer"),
    ],
)
def test_assign_errors(counts: dict, fraction: float, seed, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        assign_splits(counts, fraction, seed)


@settings(max_examples=60, deadline=None)
@given(
    st.dictionaries(st.text("abc-0123", min_size=1, max_size=6), st.integers(0, 5000), max_size=25),
    st.floats(0.0, 1.0),
    st.integers(0, 2**32),
)
def test_assign_properties(counts: dict[str, int], fraction: float, seed: int) -> None:
    splits = assign_splits(counts, fraction, seed)
    assert splits.keys() == counts.keys()
    assert set(splits.values()) <= {"train", "val"}
    assert splits == assign_splits(dict(sorted(counts.items())), fraction, seed)
    if len(counts) >= 2 and 0 < fraction < 1:
        assert set(splits.values()) == {"train", "val"}


# --- split files ------------------------------------------------------------------


def _write(tmp_path: Path, text: str, name: str = "splits.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_split_file_decides(tmp_path: Path) -> None:
    path = _write(
        tmp_path, "# my split\nsequence_id,split\n\nrun-a-000, train\nrun-a-001,val\nrun,b,train\n"
    )
    assert load_split_file(path) == {"run-a-000": "train", "run-a-001": "val", "run,b": "train"}
    counts = {"run-a-000": 10, "run-a-001": 10, "run,b": 3}
    assert assign_splits(counts, 0.3, seed=0, split_file=str(path)) == {
        "run,b": "train",
        "run-a-000": "train",
        "run-a-001": "val",
    }


def test_split_file_unknown_sequence_names_line(tmp_path: Path) -> None:
    path = _write(tmp_path, "a,train\nb,val\nghost,val\n")
    with pytest.raises(
        ConfigError,
        match=r"splits.csv:3: sequence 'ghost' is not in the dataset; known sequences: a, b",
    ):
        assign_splits({"a": 1, "b": 1}, 0.3, 0, split_file=path)


def test_split_file_missing_sequence(tmp_path: Path) -> None:
    path = _write(tmp_path, "a,train\n")
    with pytest.raises(
        ConfigError, match=r"splits.csv: 1 sequence\(s\) are not listed, e.g. \['b'\]"
    ):
        assign_splits({"a": 1, "b": 1}, 0.3, 0, split_file=path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "a,train\nb,test\n",
            r"splits.csv:2: split 'test' of sequence 'b' must be 'train' or 'val'",
        ),
        ("a,train\nb\n", r"splits.csv:2: 'b' is not 'sequence_id,split'"),
        (",val\n", r"splits.csv:1: ',val' is not 'sequence_id,split'"),
        (
            "a,train\n# x\na,val\n",
            r"splits.csv:3: sequence 'a' is listed again \(first on line 1\)",
        ),
    ],
)
def test_split_file_format_errors(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_split_file(_write(tmp_path, text))


def test_split_file_io_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nope.csv: split file not found"):
        load_split_file(tmp_path / "nope.csv")
    path = tmp_path / "bin.csv"
    path.write_bytes(b"\xff\xfe a,train")
    with pytest.raises(ConfigError, match="bin.csv: split file is not UTF-8 text"):
        load_split_file(path)
