"""vln_bench.evaluate gives exactly the numbers `vln-bench eval` prints."""

import csv
import json
import math

import pytest

import vln_bench
from conftest import random_predictions, run_cli


def cli_eval(cli, data, split, pred_file, *extra):
    out = run_cli(cli, "--data-dir", data, "eval", "--split", split, pred_file, "--format", "json", *extra)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.parametrize("split", ["train", "val_seen", "val_unseen"])
def test_random_predictions_give_the_cli_numbers(tmp_path, data, cli, split):
    preds = random_predictions(data, split, seed=len(split))
    f = tmp_path / f"{split}.json"
    f.write_text(json.dumps(preds))
    want = cli_eval(cli, data, split, f)
    from_path = vln_bench.evaluate(str(f), split=split, data_dir=data)
    from_list = vln_bench.evaluate(preds, split=split, data_dir=data)
    assert from_path == want  # the same floats, not only close ones
    assert from_list == want
    assert list(from_path) == list(want)  # the same keys in the same order
    assert want["episodes"] == len(preds)


def test_per_episode_rows_are_the_cli_csv(tmp_path, data, cli):
    preds = random_predictions(data, "val_seen", seed=5)
    f = tmp_path / "p.json"
    f.write_text(json.dumps(preds))
    rows_csv = tmp_path / "rows.csv"
    cli_eval(cli, data, "val_seen", f, "--per-episode", rows_csv)
    summary, rows = vln_bench.evaluate(preds, split="val_seen", data_dir=data, per_episode=True)
    with open(rows_csv) as fh:
        want = list(csv.DictReader(fh))
    assert len(rows) == len(want) == summary["episodes"]
    for ours, theirs in zip(rows, want):
        assert ours["instr_id"] == theirs["instr_id"]
        for k, v in theirs.items():
            if k != "instr_id":
                assert ours[k] == float(v), (k, ours[k], v)


def test_a_run_directory_scores_as_the_cli_scores_it(tmp_path, data, cli):
    run_dir = tmp_path / "run"
    exp = vln_bench.Experiment("val_unseen", obs="blank", plan_steps=1, data_dir=data)
    exp.run(limit=6, out=run_dir)
    want = cli_eval(cli, data, "val_unseen", run_dir, "--allow-missing")
    got = vln_bench.evaluate(run_dir, split="val_unseen", data_dir=data, allow_missing=True)
    assert got == want and got["episodes"] == 6
    journal = vln_bench.evaluate(run_dir / "episodes.jsonl", split="val_unseen", data_dir=data, allow_missing=True)
    assert journal == want


def test_skip_invalid_lists_what_it_skipped(data):
    preds = random_predictions(data, "val_seen", seed=9)
    preds[3]["trajectory"] = []
    preds[7]["instr_id"] = "999999_0"
    bad_ids = [preds[3]["instr_id"], "999999_0"]
    with pytest.raises(ValueError) as e:
        vln_bench.evaluate(preds, split="val_seen", data_dir=data)
    text = str(e.value)
    assert "2 of 1021 entries are invalid" in text
    assert "entry 3" in text and "entry 7" in text
    # Entry 7's own instruction now has no entry at all: missing, not skipped.
    got = vln_bench.evaluate(preds, split="val_seen", data_dir=data, skip_invalid=True, allow_missing=True)
    assert got["skipped"]["count"] == 2
    assert [e["instr_id"] for e in got["skipped"]["entries"]] == bad_ids
    assert got["episodes"] == 1019


def test_one_element_steps_read_as_steps(data):
    preds = random_predictions(data, "val_unseen", seed=3)
    bare = [{"instr_id": p["instr_id"], "trajectory": [[s[0]] for s in p["trajectory"]]} for p in preds]
    assert vln_bench.evaluate(bare, data_dir=data) == vln_bench.evaluate(preds, data_dir=data)


def test_numpy_numbers_and_tuples_are_read(data):
    np = pytest.importorskip("numpy")
    preds = random_predictions(data, "val_unseen", seed=4)
    mixed = [
        {"instr_id": p["instr_id"], "trajectory": [(s[0], np.float32(s[1]), np.float64(0)) for s in p["trajectory"]]}
        for p in preds
    ]
    want = vln_bench.evaluate(preds, data_dir=data)
    assert vln_bench.evaluate(mixed, data_dir=data)["success_rate"] == want["success_rate"]


@pytest.mark.parametrize(
    "call, exc, needle",
    [
        (lambda d: vln_bench.evaluate("/nonexistent/p.json", data_dir=d), FileNotFoundError, "does not exist"),
        (lambda d: vln_bench.evaluate([], data_dir="/nonexistent"), FileNotFoundError, "/nonexistent"),
        (lambda d: vln_bench.evaluate([{"instr_id": "1_0"}], data_dir=d), ValueError, "has no trajectory"),
        (lambda d: vln_bench.evaluate({"instr_id": "1_0"}, data_dir=d), ValueError, "expected a path or a list"),
        (lambda d: vln_bench.evaluate([object()], data_dir=d), TypeError, "object"),
        (lambda d: vln_bench.evaluate([], split="nosuchsplit", data_dir=d), ValueError, "nosuchsplit"),
        (lambda d: vln_bench.evaluate([], split="test", data_dir=d), ValueError, "no gold paths"),
        (lambda d: vln_bench.evaluate([], data_dir=d, allow_missing=True), ValueError, "no trajectory to score"),
        (
            lambda d: vln_bench.evaluate([{"instr_id": "1_0", "trajectory": [["a", math.nan, 0]]}], data_dir=d),
            ValueError,
            "must be a finite number",
        ),
    ],
)
def test_bad_input_is_a_one_line_exception(data, call, exc, needle):
    with pytest.raises(exc) as e:
        call(data)
    text = str(e.value)
    assert needle in text, text
    assert "\n" not in text and "panicked" not in text
