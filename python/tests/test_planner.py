"""vln_bench.Experiment: the planner of `vln-bench run` with Python plug points."""

import csv
import json

import numpy as np
import pytest

import vln_bench

ROOT_RESULTS = __import__("pathlib").Path(__file__).resolve().parents[2] / "results" / "regression"
N = 24


def records(run_dir):
    lines = (run_dir / "episodes.jsonl").read_text().splitlines()
    return {r["instr_id"]: r for r in map(json.loads, lines)}


def regression_trajectories(cell):
    """The committed trajectories of the Rust planner (`vln-bench regress`), first N."""
    with open(ROOT_RESULTS / f"{cell}.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {r["instr_id"]: r["trajectory"].split() for r in rows[:N]}


class Ensemble:
    """The shipped compatibility ensemble, through the package, as a Python scorer."""

    name = "ensemble"

    def __init__(self):
        self.inner = vln_bench.CompatScorer()
        self.calls = 0

    def score(self, instruction, candidates):
        self.calls += 1
        assert all(c.features.shape == (len(c), vln_bench.FEATURE_DIM) for c in candidates)
        return self.inner.score(instruction, candidates)


class GroundTruth:
    """The real observation of every future viewpoint, read through the package."""

    name = "truth"

    def __init__(self, data):
        self.obs = vln_bench.Observations(data)

    def observe(self, scan, visited, target):
        assert target not in visited
        return self.obs.at(scan, target).features


@pytest.fixture(scope="module")
def pathdreamer(data):
    return vln_bench.Experiment("val_unseen", obs="pathdreamer", plan_steps=3, data_dir=data)


def test_a_python_scorer_returning_the_ensembles_scores_reproduces_the_planner(tmp_path, data, pathdreamer):
    shipped = tmp_path / "shipped"
    pathdreamer.run(limit=N, out=shipped)
    scorer = Ensemble()
    exp = vln_bench.Experiment("val_unseen", obs="pathdreamer", plan_steps=3, scorer=scorer, data_dir=data)
    summary = exp.run(limit=N, out=tmp_path / "python")
    assert scorer.calls > N
    ours, theirs = records(tmp_path / "python"), records(shipped)
    assert ours == theirs  # every decision, candidate, score and metric
    want = regression_trajectories("pathdreamer-h3")
    assert {k: [s[0] for s in r["trajectory"]] for k, r in ours.items()} == want
    assert summary["episodes"] == N
    config = json.loads((tmp_path / "python" / "config.json").read_text())
    assert config["plug_ins"] == {"scorer": "ensemble"}


def test_a_python_source_of_the_truth_is_the_gt_source(tmp_path, data):
    gt = vln_bench.Experiment("val_unseen", obs="gt", plan_steps=2, data_dir=data)
    gt.run(limit=N, out=tmp_path / "gt")
    source = GroundTruth(data)
    exp = vln_bench.Experiment("val_unseen", plan_steps=2, source=source, scorer=Ensemble(), data_dir=data)
    exp.run(limit=N, out=tmp_path / "python")
    assert records(tmp_path / "python") == records(tmp_path / "gt")
    assert {k: [s[0] for s in r["trajectory"]] for k, r in records(tmp_path / "gt").items()} == (
        regression_trajectories("gt-h2")
    )


class Failing:
    name = "failing"

    def __init__(self, after):
        self.after, self.calls, self.inner = after, 0, vln_bench.CompatScorer()

    def score(self, instruction, candidates):
        self.calls += 1
        if self.calls > self.after:
            raise KeyError("the scorer gave up")
        return self.inner.score(instruction, candidates)


def test_an_exception_in_a_plug_in_stops_the_run_and_loses_nothing(tmp_path, data):
    out = tmp_path / "run"
    exp = vln_bench.Experiment("val_unseen", obs="blank", plan_steps=1, scorer=Failing(40), data_dir=data)
    with pytest.raises(KeyError, match="the scorer gave up"):
        exp.run(limit=N, out=out)
    kept = records(out)
    assert 0 < len(kept) < N
    # A rerun resumes: the finished episodes are not planned again, and the whole run is
    # what an uninterrupted one gives.
    resumed = Failing(10**9)
    exp = vln_bench.Experiment("val_unseen", obs="blank", plan_steps=1, scorer=resumed, data_dir=data)
    summary = exp.run(limit=N, out=out)
    assert summary["episodes"] == N
    clean = tmp_path / "clean"
    exp = vln_bench.Experiment("val_unseen", obs="blank", plan_steps=1, scorer=Failing(10**9), data_dir=data)
    assert exp.run(limit=N, out=clean) == summary
    assert records(out) == records(clean)
    for k, r in kept.items():
        assert records(out)[k] == r


def test_plug_in_mistakes_are_clear(tmp_path, data):
    class Short:
        name = "short"

        def score(self, instruction, candidates):
            return [0.0]

    exp = vln_bench.Experiment("val_unseen", obs="blank", plan_steps=1, scorer=Short(), data_dir=data)
    with pytest.raises(ValueError, match="returned 1 scores for"):
        exp.run(limit=2, out=tmp_path / "a")

    class Wrong:
        def observe(self, scan, visited, target):
            return np.zeros(7)

    exp = vln_bench.Experiment("val_unseen", plan_steps=1, source=Wrong(), data_dir=data)
    with pytest.raises(ValueError, match="returned 7 numbers"):
        exp.run(limit=2, out=tmp_path / "b")
    with pytest.raises(TypeError, match="observe"):
        vln_bench.Experiment("val_unseen", source=object(), data_dir=data)
    with pytest.raises(ValueError, match="plan_steps"):
        vln_bench.Experiment("val_unseen", plan_steps=9, data_dir=data)
    with pytest.raises(ValueError, match="unknown observation source"):
        vln_bench.Experiment("val_unseen", obs="dreams", data_dir=data)


def test_ctrl_c_stops_a_run_between_episodes_and_it_resumes(tmp_path, data):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    script = (
        "import vln_bench, sys\n"
        f"exp = vln_bench.Experiment('val_unseen', obs='blank', plan_steps=1, data_dir={str(data)!r})\n"
        "print('loaded', flush=True)\n"
        "try:\n"
        f"    exp.run(limit=60, out={str(out)!r})\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
        "    sys.exit(3)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "loaded"
    journal = out / "episodes.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and (not journal.exists() or len(journal.read_text().splitlines()) < 5):
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    rest, _ = p.communicate(timeout=120)
    assert p.returncode == 3 and "interrupted" in rest
    kept = records(out)
    assert 5 <= len(kept) < 60
    exp = vln_bench.Experiment("val_unseen", obs="blank", plan_steps=1, data_dir=data)
    assert exp.run(limit=60, out=out)["episodes"] == 60
    after = records(out)
    assert all(after[k] == r for k, r in kept.items())
