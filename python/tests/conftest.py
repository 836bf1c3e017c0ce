"""Shared fixtures: the real data beside the checkout, the shipped models, the CLI binary."""

import json
import os
import pathlib
import random
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def data_dir() -> pathlib.Path:
    env = os.environ.get("VLN_BENCH_DATA")
    return pathlib.Path(env) if env else ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def data():
    d = data_dir()
    if not (d / "connectivity" / "scans.txt").is_file():
        pytest.fail(f"the real data is needed at {d} (set VLN_BENCH_DATA)")
    return d


@pytest.fixture(scope="session")
def cli():
    """The vln-bench binary built from this checkout (release preferred)."""
    env = os.environ.get("VLN_BENCH_BIN")
    candidates = [pathlib.Path(env)] if env else []
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    candidates += [target / "release" / "vln-bench", target / "debug" / "vln-bench"]
    for c in candidates:
        if c.is_file():
            return c
    found = shutil.which("vln-bench")
    if found:
        return pathlib.Path(found)
    pytest.fail("no vln-bench binary: build it with `cargo build --release` (or set VLN_BENCH_BIN)")


def run_cli(cli, *args):
    out = subprocess.run([str(cli), *map(str, args)], capture_output=True, text=True)
    return out


class Graph:
    """A scan's graph from its connectivity file: R2R's undirected navigation edges."""

    def __init__(self, path):
        items = json.loads(pathlib.Path(path).read_text())
        self.ids = [it["image_id"] for it in items]
        self.items = items
        inc = {it["image_id"] for it in items if it["included"]}
        self.adj = {v: set() for v in inc}
        for i, it in enumerate(items):
            if not it["included"]:
                continue
            for j, u in enumerate(it["unobstructed"]):
                if u and items[j]["included"] and j != i:
                    self.adj[it["image_id"]].add(items[j]["image_id"])
                    self.adj[items[j]["image_id"]].add(it["image_id"])


def load_split(data, split):
    return json.loads((data / "R2R" / f"R2R_{split}.json").read_text())


def random_predictions(data, split, seed, every=1):
    """Random walks from each episode's start: early stops, gold prefixes, overshoots and
    turns in place, as `tests/eval_cli.rs` makes them."""
    rng = random.Random(seed)
    graphs = {}
    out = []
    k = 0
    for path in load_split(data, split):
        g = graphs.get(path["scan"])
        if g is None:
            g = graphs[path["scan"]] = Graph(data / "connectivity" / f"{path['scan']}_connectivity.json")
        for i in range(len(path["instructions"])):
            k += 1
            if k % every:
                continue
            gold = path["path"]
            kind = rng.randrange(4)
            if kind == 0:
                nodes = [gold[0]]
            elif kind == 1:
                nodes = list(gold)
            else:
                nodes = gold[: rng.randrange(1, len(gold) + 1)]
                for _ in range(rng.randrange(0, 6)):
                    nb = sorted(g.adj[nodes[-1]])
                    if not nb:
                        break
                    nodes.append(rng.choice(nb))
            traj = []
            for n in nodes:
                for _ in range(2 if rng.random() < 0.2 else 1):
                    traj.append([n, rng.uniform(0, 6.283), 0.0])
            out.append({"instr_id": f"{path['path_id']}_{i}", "trajectory": traj})
    return out
