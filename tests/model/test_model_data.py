"""Dataset: cube layout, targets from label states, index, lazy per-worker handles."""

from __future__ import annotations

import functools
import pickle
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from support.model import make_dataset  # noqa: E402

from rdbev_data.errors import LabelError, ModelError  # noqa: E402
from rdbev_data.model import (  # noqa: E402
    RdBevFrames,
    batch_loader,
    cube_to_input,
    labels_to_targets,
)
from rdbev_data.store import open_dataset  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("data") / "ds.zarr", resolutions=(0.5,))


def test_cube_to_input_channel_order() -> None:
    rng = np.random.default_rng(0)
    cube = rng.integers(-3000, 3000, (2, 8, 5, 4, 2), dtype=np.int16)
    x = cube_to_input(cube)
    assert x.dtype == torch.float32 and tuple(x.shape) == (2, 16, 5, 4)
    for c in range(2):
        for rx in range(8):
            assert np.array_equal(x[c, rx].numpy(), cube[c, rx, :, :, 0])  # re rx0..rx7
            assert np.array_equal(x[c, 8 + rx].numpy(), cube[c, rx, :, :, 1])  # im rx0..rx7
    with pytest.raises(ModelError, match="not \\(chirp, rx, range, doppler, 2\\)"):
        cube_to_input(cube[..., 0])


def cube_to_input_reference(cube: np.ndarray) -> np.ndarray:
    """The plain numpy conversion the numba kernel must match exactly."""
    return np.concatenate([cube[..., 0], cube[..., 1]], axis=1).astype(np.float32)


@pytest.mark.parametrize("shape", [(2, 8, 200, 128, 2), (1, 3, 5, 7, 2), (2, 1, 1, 1, 2)])
def test_cube_to_input_matches_the_numpy_reference(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(sum(shape))
    cube = rng.integers(-(2**15), 2**15, shape).astype(np.int16)
    cube.flat[:2] = [-(2**15), 2**15 - 1]
    out = torch.full((shape[0], 2 * shape[1], shape[2], shape[3]), float("nan"))
    assert cube_to_input(cube, out) is out
    assert np.array_equal(out.numpy(), cube_to_input_reference(cube))
    strided = np.asfortranarray(cube)  # any layout in, the same values out
    assert np.array_equal(cube_to_input(strided).numpy(), cube_to_input_reference(cube))


def test_cube_to_input_refuses_a_wrong_out() -> None:
    cube = np.zeros((2, 8, 5, 4, 2), np.int16)
    for out in (
        torch.empty(2, 16, 5, 5),
        torch.empty(2, 16, 5, 4, dtype=torch.float64),
        torch.empty(2, 16, 4, 5).transpose(2, 3),
    ):
        with pytest.raises(ModelError, match=r"out must be a contiguous float32 tensor of shape"):
            cube_to_input(cube, out)


def test_labels_to_targets() -> None:
    state = np.array([[0, 1], [2, 3]], np.uint8)
    t = labels_to_targets(state)
    assert t["target"].tolist() == [[0.0, 0.0], [0.0, 1.0]]
    assert t["sup"].tolist() == [[False, False], [True, True]]
    assert t["unknown"].tolist() == [[False, True], [False, False]]


def test_frames_index_and_items(dataset: Path) -> None:
    frames = RdBevFrames(dataset, "train", 0.5)
    assert len(frames) == 10 and frames.sequence_ids == ["seq-a", "seq-b"]
    assert frames.locate(0) == ("seq-a", 0) and frames.locate(5) == ("seq-a", 5)
    assert frames.locate(6) == ("seq-b", 0) and frames.locate(9) == ("seq-b", 3)
    assert list(frames.sequence_range("seq-b")) == [6, 7, 8, 9]
    with pytest.raises(IndexError, match="out of range"):
        frames.locate(10)
    item = frames[7]
    seq = open_dataset(dataset).sequence("seq-b")
    assert torch.equal(item["rd"], cube_to_input(seq.cube(1)))
    state = np.asarray(seq.labels("0.5")[1])
    assert torch.equal(item["target"], torch.from_numpy(state == 3).float())
    assert torch.equal(item["sup"], torch.from_numpy(state >= 2))
    assert torch.equal(item["unknown"], torch.from_numpy(state == 1))
    assert int(item["index"]) == 7
    assert frames.dataset_id == open_dataset(dataset).record["dataset_id"]


def test_no_handles_before_first_item_and_pickle(dataset: Path) -> None:
    frames = RdBevFrames(dataset, "val", 0.5)
    assert frames._dataset is None and frames._readers == {}
    frames[0]
    assert frames._dataset is not None
    # what DataLoader workers get under spawn: no handles, reopened lazily
    clone = pickle.loads(pickle.dumps(frames))
    assert clone._dataset is None and clone._readers == {}
    assert torch.equal(clone[1]["rd"], frames[1]["rd"])


def test_workers_give_the_same_batches(dataset: Path) -> None:
    frames = RdBevFrames(dataset, "train", 0.5)
    plain = list(torch.utils.data.DataLoader(frames, batch_size=4))
    forked = list(torch.utils.data.DataLoader(frames, batch_size=4, num_workers=2))
    assert len(plain) == len(forked) == 3
    for a, b in zip(plain, forked, strict=True):
        assert torch.equal(a["rd"], b["rd"]) and torch.equal(a["target"], b["target"])


def test_batched_reads_equal_single_items(dataset: Path) -> None:
    frames = RdBevFrames(dataset, "train", 0.5)
    batch = frames[[7, 2, 9]]
    assert tuple(batch["rd"].shape) == (3, 2, 16, 32, 16)
    assert batch["index"].tolist() == [7, 2, 9]
    for b, i in enumerate([7, 2, 9]):
        item = frames[i]
        for key in ("rd", "target", "sup", "unknown"):
            assert torch.equal(batch[key][b], item[key]), key
        state = labels_to_targets(
            np.asarray(
                open_dataset(dataset)
                .sequence(frames.locate(i)[0])
                .labels("0.5")[frames.locate(i)[1]]
            )
        )
        assert torch.equal(batch["target"][b], state["target"])
    plain = list(batch_loader(frames, 4))
    assert [len(b["index"]) for b in plain] == [4, 4, 2]
    assert torch.cat([b["index"] for b in plain]).tolist() == list(range(10))
    g = torch.Generator().manual_seed(5)
    shuffled = list(
        batch_loader(
            frames,
            4,
            loader_workers=2,
            sampler=torch.utils.data.RandomSampler(frames, generator=g),
        )
    )
    order = torch.cat([b["index"] for b in shuffled]).tolist()
    assert sorted(order) == list(range(10)) and order != list(range(10))
    for b in shuffled:
        assert torch.equal(b["rd"], frames[b["index"].tolist()]["rd"])


def _record_worker(folder: Path, worker_id: int) -> None:
    import numcodecs.blosc

    (folder / f"worker-{worker_id}").write_text(repr(numcodecs.blosc.use_threads))


def test_worker_batches_are_one_shared_block_and_user_init_runs(
    dataset: Path, tmp_path: Path
) -> None:
    frames = RdBevFrames(dataset, "train", 0.5)
    init = functools.partial(_record_worker, tmp_path)
    for batch in batch_loader(frames, 4, loader_workers=2, worker_init_fn=init):
        assert len({t.untyped_storage().data_ptr() for t in batch.values()}) == 1
        assert batch["rd"].is_shared()
        want = frames[batch["index"].tolist()]
        assert list(batch) == list(want) == ["rd", "index", "target", "sup", "unknown"]
        for key, value in want.items():
            assert batch[key].dtype == value.dtype and torch.equal(batch[key], value), key
    # one blosc thread per worker, then the caller's init
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {
        "worker-0": "False",
        "worker-1": "False",
    }


def test_batch_loader_workers_is_the_old_name_of_loader_workers(dataset: Path) -> None:
    frames = RdBevFrames(dataset, "train", 0.5)
    assert batch_loader(frames, 4, loader_workers=1).num_workers == 1
    with pytest.warns(DeprecationWarning, match=r"batch_loader\(workers=\.\.\.\) is deprecated"):
        assert batch_loader(frames, 4, workers=1).num_workers == 1
    with pytest.raises(ModelError, match="loader_workers = -1 must be >= 0"):
        batch_loader(frames, 4, loader_workers=-1)
    with pytest.raises(ModelError, match="loader_workers = True must be an integer"):
        batch_loader(frames, 4, loader_workers=True)


def test_without_labels(dataset: Path) -> None:
    frames = RdBevFrames(dataset, None, 0.35, labels=False)  # no labels at 0.35: fine
    assert len(frames) == 14 and set(frames[0]) == {"rd", "index"}


def test_errors(dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(LabelError, match="no labels at resolution '0.4'"):
        RdBevFrames(dataset, "train", 0.4)
    with pytest.raises(ModelError, match="split 'test' has no frames"):
        RdBevFrames(dataset, "test", 0.5)
    with pytest.raises(ModelError, match="resolution -1"):
        RdBevFrames(dataset, "train", -1)
