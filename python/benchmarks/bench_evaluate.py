"""vln_bench.evaluate against `vln-bench eval` on the same predictions file, in one run:
the wall time of each (median of --repeat runs; the binary's time includes its start).

usage: python benchmarks/bench_evaluate.py [--split train] [--bin target/release/vln-bench]
"""
import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from conftest import random_predictions  # noqa: E402

import vln_bench  # noqa: E402


def main():
    here = pathlib.Path(__file__).resolve().parents[2]
    p = argparse.ArgumentParser()
    p.add_argument("--data-dir", default=os.environ.get("VLN_BENCH_DATA", here.parent / "shared" / "data"))
    p.add_argument("--split", default="train")
    p.add_argument("--bin", default=here / "target" / "release" / "vln-bench")
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    data = pathlib.Path(args.data_dir)
    preds = random_predictions(data, args.split, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        f = pathlib.Path(tmp) / "p.json"
        f.write_text(json.dumps(preds))
        cli, py = [], []
        for _ in range(args.repeat):
            t = time.perf_counter()
            out = subprocess.run([str(args.bin), "--data-dir", str(data), "eval", "--split", args.split, str(f)],
                                 capture_output=True, text=True, check=True)
            cli.append(time.perf_counter() - t)
            t = time.perf_counter()
            got = vln_bench.evaluate(str(f), split=args.split, data_dir=data)
            py.append(time.perf_counter() - t)
            assert got == json.loads(out.stdout)
    c, q = statistics.median(cli), statistics.median(py)
    print(json.dumps({"split": args.split, "entries": len(preds), "cli_seconds": round(c, 4),
                      "python_seconds": round(q, 4), "ratio": round(q / c, 3)}))


if __name__ == "__main__":
    main()
