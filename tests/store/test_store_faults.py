"""Remote reads through failing servers (fault_servers.py), over HTTP (a static server)
and S3 (moto behind a failing proxy): at a 20 % fault rate every command gives what
local reads give; at 100 % each ends after its tries with one error line; `rdbev
validate` reports an unreadable shard as a problem of its array and frames and goes on."""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from rdbev_cli.main import cli
from support.fault_servers import (
    KINDS,
    Faults,
    FaultServer,
    FaultyProxyHandler,
    FaultyStaticHandler,
)
from support.s3 import BUCKET, bucket_options, moto_s3

from rdbev_data.eval import open_predictions, run_baseline
from rdbev_data.store import (
    RemoteReadError,
    dataset_summary,
    open_dataset,
    parse_storage_options,
    validate_dataset,
)

# Tiny waits keep the tests fast; with 8 retries, a read failing all 9 tries at a 20 %
# fault rate is a 1 in 2 million event.
FLAKY = ["retries=8", "retry_backoff=0.001", "retry_backoff_max=0.01"]
DOWN = ["retries=3", "retry_backoff=0.001", "retry_backoff_max=0.01"]

# The last failure each fault kind leaves in the error, per back-end.
REASONS = {
    "http": {
        "503": "HTTP 503 Service Unavailable",
        "429": "HTTP 429 Too Many Requests",
        "close": "connection failed (Server disconnected)",
        "cut": "body cut short (Response payload is not completed",
        "short": "short body: ",
        "hang": "no answer in 0.5 s (timeout)",
    },
    "s3": {
        "503": "HTTP 503 SlowDown",
        "429": "HTTP 429 SlowDown",
        "close": "connection failed (Connection was closed before we received a valid response",
        "cut": "body cut short (Response payload is not completed",
        "short": "short body: ",
        "hang": "no answer (Read timeout on endpoint URL",
    },
}

# A whole shard read: on S3 the HEAD before it fails, and a HEAD has no body to name the error.
WHOLE_503 = {"http": "HTTP 503 Service Unavailable", "s3": "HTTP 503"}


@dataclass
class Remote:
    """A failing server holding good.zarr and preds.zarr; ``connect``: the storage
    options that reach it (none for HTTP; the endpoint and keys for S3)."""

    kind: str
    base: str
    faults: Faults
    connect: list[str]

    def url(self, name: str) -> str:
        return f"{self.base}/{name}"

    def pairs(self, policy: list[str]) -> list[str]:
        return [*self.connect, *policy]

    def options(self, policy: list[str]) -> dict:
        return parse_storage_options(self.pairs(policy))

    def args(self, policy: list[str]) -> list[str]:
        return [arg for pair in self.pairs(policy) for arg in ("--storage-option", pair)]


@pytest.fixture(scope="module")
def www(good_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """good.zarr and its range-energy predictions preds.zarr."""
    folder = tmp_path_factory.mktemp("faulty-www")
    shutil.copytree(good_dataset, folder / "good.zarr")
    run_baseline(folder / "good.zarr", 5.0, "range-energy", folder / "preds.zarr", split="all")
    return folder


@pytest.fixture(scope="module", params=["http", "s3"])
def remote(request: pytest.FixtureRequest, www: Path) -> Iterator[Remote]:
    if request.param == "http":
        with FaultServer(FaultyStaticHandler, Faults(), root=www) as server:
            yield Remote("http", server.url().rstrip("/"), server.faults, [])
        return
    pytest.importorskip("s3fs")
    pytest.importorskip("moto.server")
    with moto_s3(www, ["good.zarr", "preds.zarr"]) as endpoint:
        upstream = ("127.0.0.1", int(endpoint.rsplit(":", 1)[1]))
        with FaultServer(FaultyProxyHandler, Faults(), upstream=upstream) as proxy:
            yield Remote(
                "s3", f"s3://{BUCKET}", proxy.faults, bucket_options(proxy.url().rstrip("/"))
            )


@pytest.fixture
def faults(remote: Remote) -> Iterator[Faults]:
    """The server's faults, reset after each test."""
    yield remote.faults
    remote.faults.rate, remote.faults.kinds = 0.0, KINDS
    remote.faults.always.clear()


@pytest.fixture(scope="module")
def run(www: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny model trained for one epoch on good.zarr (local), on one torch thread as
    in tests/model (busy-waiting OpenMP threads crawl on a shared 2-core machine)."""
    torch = pytest.importorskip("torch")
    folder = tmp_path_factory.mktemp("faulty-run") / "run"
    args = ["train", str(www / "good.zarr"), "--res", "5", "--preset", "tiny", "--epochs", "1"]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        ok(invoke(*args, "--device", "cpu", "--no-progress", "-o", str(folder)))
    finally:
        torch.set_num_threads(threads)
    return folder


PREDICT = ["--device", "cpu", "--no-progress", "--split", "val", "--batch-size", "2"]


@pytest.fixture(scope="module")
def local_predictions(www: Path, run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``run``'s predictions of good.zarr's val split, read locally."""
    out = tmp_path_factory.mktemp("faulty-predict") / "local.zarr"
    ok(invoke("predict", str(run), str(www / "good.zarr"), "-o", str(out), *PREDICT))
    return out


def invoke(*args: str) -> Result:
    return CliRunner().invoke(cli, list(args))


def ok(result: Result) -> str:
    assert result.exit_code == 0, result.output
    return result.stdout


def one_error_line(result: Result) -> str:
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


def same_probs(a: Path | str, b: Path | str) -> None:
    pa, pb = open_predictions(a), open_predictions(b)
    assert pa.sequence_ids() == pb.sequence_ids() and pa.sequence_ids()
    for seq_id in pa.sequence_ids():
        np.testing.assert_array_equal(np.asarray(pa.probs(seq_id)), np.asarray(pb.probs(seq_id)))


@pytest.mark.timeout(300)
def test_commands_at_20_percent_faults_equal_local(
    remote: Remote, faults: Faults, www: Path, tmp_path: Path
) -> None:
    faults.rate = 0.2
    before = dict(faults.counts)
    url, local = remote.url("good.zarr"), str(www / "good.zarr")
    ds = open_dataset(url, remote.options(FLAKY))
    mine = open_dataset(local)
    assert {**dataset_summary(ds), "location": ""} == {**dataset_summary(mine), "location": ""}
    assert ds.index().equals(mine.index())
    for seq in ("drive-0000", "drive-0001"):
        remote_seq, local_seq = ds.sequence(seq), mine.sequence(seq)
        np.testing.assert_array_equal(remote_seq.cubes(0, 5), local_seq.cubes(0, 5))
        np.testing.assert_array_equal(remote_seq.points(3), local_seq.points(3))
        np.testing.assert_array_equal(
            np.asarray(remote_seq.labels("5.0")), np.asarray(local_seq.labels("5.0"))
        )

    flaky = remote.args(FLAKY)
    info = ok(invoke("info", url, "--json", *flaky))
    assert info.replace(url, "X") == ok(invoke("info", local, "--json")).replace(local, "X")
    validated = ok(invoke("validate", url, *flaky))
    assert validated == ok(invoke("validate", local)).replace(local, url)

    scoring = ["--res", "5.0", "--split", "all", "--json", "-"]
    remote_eval = ok(invoke("eval", url, remote.url("preds.zarr"), *scoring, *flaky))
    local_eval = ok(invoke("eval", local, str(www / "preds.zarr"), *scoring))
    assert json.loads(remote_eval) == json.loads(local_eval)

    out = tmp_path / "energy.zarr"
    args = ["--res", "5.0", "--method", "range-energy", "--split", "all"]
    ok(invoke("baselines", url, *args, "-o", str(out), *flaky))
    same_probs(out, www / "preds.zarr")

    served = {k: faults.counts[k] - before.get(k, 0) for k in (*KINDS, "ok")}
    assert all(served[k] > 0 for k in KINDS), served  # every kind of fault was met


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_predict_and_loader_at_20_percent_faults_equal_local(
    remote: Remote,
    faults: Faults,
    www: Path,
    run: Path,
    local_predictions: Path,
    tmp_path: Path,
) -> None:
    torch = pytest.importorskip("torch")
    from rdbev_data.model import RdBevFrames, batch_loader

    faults.rate = 0.2
    url, local = remote.url("good.zarr"), str(www / "good.zarr")
    out = tmp_path / "r.zarr"
    ok(invoke("predict", str(run), url, "-o", str(out), *PREDICT, *remote.args(FLAKY)))
    same_probs(out, local_predictions)

    frames = RdBevFrames(url, "val", 5.0, storage_options=remote.options(FLAKY))
    batches = list(batch_loader(frames, 2, loader_workers=2))  # each worker has its own session
    want = list(batch_loader(RdBevFrames(local, "val", 5.0), 2))
    assert len(batches) == len(want) == 3
    for got, expected in zip(batches, want, strict=True):
        assert set(got) == set(expected)
        for key in expected:
            torch.testing.assert_close(got[key], expected[key], rtol=0, atol=0)


@pytest.mark.timeout(300)
def test_commands_at_100_percent_faults_end_with_one_line(
    remote: Remote, faults: Faults, www: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    faults.rate = 1.0
    url = remote.url("good.zarr")
    commands = {
        "info": ["info", url],
        "validate": ["validate", url],
        "eval": ["eval", url, str(www / "preds.zarr"), "--res", "5.0", "--split", "all"],
        "baselines": ["baselines", url, "--res", "5.0", "--method", "range-energy", "-o"],
        "train": ["train", url, "--res", "5", "--preset", "tiny", "-o", str(tmp_path / "t")],
    }
    commands["baselines"].append(str(tmp_path / "b.zarr"))
    try:
        trained = str(request.getfixturevalue("run"))
        commands["predict"] = [
            "predict",
            trained,
            url,
            "-o",
            str(tmp_path / "p"),
            "--device",
            "cpu",
        ]
    except pytest.skip.Exception:  # no torch
        pass
    for name, args in commands.items():
        line = one_error_line(invoke(*args, *remote.args(DOWN)))
        assert line.startswith(f"error: cannot read the root metadata at {url}/zarr.json"), line
        assert "on all 4 tries in " in line, (name, line)
        assert "rerun later, or retry for longer with --storage-option retries=N (now 3)" in line
    assert not (tmp_path / "b.zarr").exists()

    # 4 tries are 4 requests: the back-end's own retries (s3fs', botocore's) are off
    faults.kinds = ("503",)
    served = sum(faults.counts.values())
    one_error_line(invoke("info", url, *remote.args(DOWN)))
    assert sum(faults.counts.values()) - served == 4


@pytest.mark.timeout(300)
def test_errors_name_the_sequence_array_and_fault(remote: Remote, faults: Faults) -> None:
    url = remote.url("good.zarr")
    reader = open_dataset(url, remote.options([*DOWN, "timeout=0.5"])).sequence("drive-0001")
    reader.cube(0)
    faults.rate = 1.0
    for kind, reason in REASONS[remote.kind].items():
        faults.kinds = (kind,)
        with pytest.raises(RemoteReadError) as caught:
            reader.labels("5.0")[2]
        message = str(caught.value)
        assert message.startswith(
            f"cannot read sequence 'drive-0001', labels/5.0/state at {url}/sequences/"
            "drive-0001/labels/5.0/state/c/0/0/0 (last "
        ), message
        assert reason in message and "on all 4 tries" in message, message
        if kind == "short":
            assert "(cut in transit, or the file on the server is truncated)" in message


@pytest.mark.timeout(300)
def test_eval_and_train_name_the_sequence_and_array(
    remote: Remote, faults: Faults, www: Path, tmp_path: Path
) -> None:
    url = remote.url("good.zarr")
    faults.always.add("good.zarr/sequences/drive-0001/labels/5.0/state/c/")
    scoring = ["--res", "5.0", "--split", "all"]
    line = one_error_line(
        invoke("eval", url, str(www / "preds.zarr"), *scoring, *remote.args(DOWN))
    )
    assert line.startswith(
        f"error: cannot read sequence 'drive-0001', labels/5.0/state at {url}/sequences/"
        "drive-0001/labels/5.0/state/c/0/0/0 "
    ), line
    assert "on all 4 tries in " in line, line

    torch = pytest.importorskip("torch")
    faults.always.clear()
    faults.always.add("/radar/cube/c/")  # every cube shard, of every sequence
    args = ["train", url, "--res", "5", "--preset", "tiny", "--epochs", "1", "--device", "cpu"]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        result = invoke(*args, "--no-progress", "-o", str(tmp_path / "t"), *remote.args(DOWN))
    finally:
        torch.set_num_threads(threads)
    line = one_error_line(result)
    assert re.match(
        rf"error: cannot read sequence 'drive-000[01]', radar/cube at {re.escape(url)}/"
        r"sequences/drive-000[01]/radar/cube/c/",
        line,
    ), line
    assert "on all 4 tries in " in line, line


@pytest.mark.timeout(300)
def test_a_worker_that_cannot_read_raises_one_line(remote: Remote, faults: Faults) -> None:
    pytest.importorskip("torch")
    from rdbev_data.model import RdBevFrames, batch_loader

    frames = RdBevFrames(remote.url("good.zarr"), "val", 5.0, storage_options=remote.options(DOWN))
    faults.rate = 1.0  # the workers open the dataset again, and fail
    with pytest.raises(RemoteReadError) as caught:
        list(batch_loader(frames, 2, loader_workers=2))
    message = str(caught.value)
    assert "\n" not in message and "Traceback" not in message, message
    assert message.startswith(f"cannot read the root metadata at {remote.url('good.zarr')}/")
    assert "on all 4 tries" in message


@pytest.mark.timeout(300)
def test_validate_reports_an_unreadable_shard_and_goes_on(remote: Remote, faults: Faults) -> None:
    url = remote.url("good.zarr")
    faults.always.add("good.zarr/sequences/drive-0000/radar/cube/c/0/")  # shard 0 of 2
    problems = validate_dataset(url, remote.options(DOWN))
    assert len(problems) == 1, problems  # frames 16..19 read, and everything else
    expected = (
        "sequences/drive-0000/radar/cube: frames 0..15 (shard 0): cannot be read from "
        f"{url}/sequences/drive-0000/radar/cube/c/0/0/0/0/0/0: {WHOLE_503[remote.kind]}, "
        "on all 4 tries in "
    )
    assert re.fullmatch(re.escape(expected) + r"[0-9.]+ s", problems[0]), problems
    result = invoke("validate", url, *remote.args(DOWN))
    assert result.exit_code == 1 and result.stdout.count("cannot be read") == 1, result.output

    faults.always.add("good.zarr/sequences/drive-0000/radar/")  # every radar array
    line = one_error_line(invoke("validate", url, *remote.args(DOWN)))
    assert line.startswith("error: validation stopped: 3 shards in a row could not be read; ")
    assert f"at {url}/sequences/drive-0000/radar/" in line, line


def test_a_bad_retry_option_is_one_line(remote: Remote) -> None:
    url = remote.url("good.zarr")
    for pair, text in {
        "retries=-1": "storage option retries=-1 is not a whole number 0..100",
        "retries=two": "storage option retries='two' is not a whole number",
        "timeout=0": "storage option timeout=0 is not a number of seconds more than 0",
        "retry_backoff=x": "storage option retry_backoff='x' is not a number of seconds",
    }.items():
        line = one_error_line(invoke("info", url, *remote.args([pair])))
        assert text in line, line
