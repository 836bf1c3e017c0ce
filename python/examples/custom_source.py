"""A Python observation source in the paper's planner: a world model that imagines every
unvisited viewpoint of a candidate, here the nearest-neighbour baseline through the package
(put your own world model in `observe`).

usage: python examples/custom_source.py [EPISODES]   (from the repository root)
"""
import sys

import vln_bench


class NearestNeighbourWorld:
    name = "nn-world"  # recorded in the run's config.json

    def __init__(self):
        self.world = vln_bench.WorldModel.load("nn")

    def observe(self, scan, visited, target, imagined):
        # visited: the real viewpoints so far; imagined: the candidate's unvisited ones
        # before target. Return target's features (vln_bench.FEATURE_DIM numbers).
        rollout = self.world.imagine(scan, visited, imagined + [target])
        return rollout[-1].features


if __name__ == "__main__":
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else 24
    exp = vln_bench.Experiment("val_unseen", plan_steps=3, source=NearestNeighbourWorld())
    summary = exp.run(limit=limit, out="runs/examples/custom-source")
    print({k: round(v, 3) for k, v in summary.items()})
