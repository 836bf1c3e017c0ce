"""States per second of vln_bench.MatterSim in the loop agents run: at batch 64, start
episodes, then step (each agent picks a navigable location) and read every state's
navigableLocations. Run it beside upstream MatterSim with the same loop (`--module
MatterSim`, when built) to compare on one machine.

Before the timer starts, one episode is started in every scan the episodes use, so that
neither side reads a navigation graph inside the timed loop (upstream reads every scan at
its first episode, vln_bench.MatterSim each scan at its first use); that one-time cost is
reported apart, as first_episodes_seconds. cpu_seconds is the process time of the loop.

usage: python benchmarks/bench_mattersim.py [--data-dir DIR] [--batch 64] [--steps 2000]
                                            [--module vln_bench.MatterSim]
"""
import argparse
import importlib
import json
import math
import os
import pathlib
import random
import time


def main():
    here = pathlib.Path(__file__).resolve().parents[2]
    p = argparse.ArgumentParser()
    p.add_argument("--data-dir", default=os.environ.get("VLN_BENCH_DATA", here.parent / "shared" / "data"))
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--module", default="vln_bench.MatterSim")
    args = p.parse_args()
    MatterSim = importlib.import_module(args.module)
    data = pathlib.Path(args.data_dir)
    episodes = json.loads((data / "R2R" / "R2R_train.json").read_text())
    rng = random.Random(0)
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(data / "connectivity"))
    sim.setRenderingEnabled(False)
    sim.setCameraResolution(640, 480)
    sim.setCameraVFOV(math.radians(60))
    sim.setDiscretizedViewingAngles(True)
    sim.setBatchSize(args.batch)
    sim.initialize()

    def new_episodes():
        chosen = [rng.choice(episodes) for _ in range(args.batch)]
        sim.newEpisode([e["scan"] for e in chosen], [e["path"][0] for e in chosen],
                       [e["heading"] for e in chosen], [0.0] * args.batch)

    # Warm-up, outside the timer and without the random generator: an episode in every scan.
    by_scan = {}
    for e in episodes:
        by_scan.setdefault(e["scan"], e)
    warm = list(by_scan.values())
    load_start = time.perf_counter()
    for i in range(0, len(warm), args.batch):
        chunk = warm[i:i + args.batch]
        chunk += [chunk[-1]] * (args.batch - len(chunk))
        sim.newEpisode([e["scan"] for e in chunk], [e["path"][0] for e in chunk],
                       [e["heading"] for e in chunk], [0.0] * args.batch)
    load_seconds = time.perf_counter() - load_start

    new_episodes()
    states = 0
    cpu_start = time.process_time()
    start = time.perf_counter()
    for step in range(args.steps):
        if step % 10 == 9:
            new_episodes()
        else:
            actions = [rng.randrange(len(s.navigableLocations)) for s in sim.getState()]
            sim.makeAction(actions, [1.0] * args.batch, [0.0] * args.batch)
        for s in sim.getState():
            for loc in s.navigableLocations:
                loc.viewpointId
        states += args.batch
    seconds = time.perf_counter() - start
    cpu_seconds = time.process_time() - cpu_start
    print(json.dumps({"module": args.module, "batch": args.batch, "states": states,
                      "seconds": round(seconds, 3), "cpu_seconds": round(cpu_seconds, 3),
                      "states_per_second": round(states / seconds),
                      "first_episodes_seconds": round(load_seconds, 3),
                      "scans": len(warm)}))


if __name__ == "__main__":
    main()
