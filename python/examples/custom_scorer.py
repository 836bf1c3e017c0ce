"""A Python scorer in the paper's planner: the shipped compatibility model's scores minus a
penalty per step. Put your own model (a PyTorch module, say) in `score`.

usage: python examples/custom_scorer.py [EPISODES]   (from the repository root)
"""
import sys

import vln_bench


class LengthPenalised:
    name = "compat-minus-length"  # recorded in the run's config.json

    def __init__(self, weight=0.05):
        self.compat = vln_bench.CompatScorer()
        self.weight = weight

    def score(self, instruction, candidates):
        # A candidate: .viewpoints (visited, then its moves) and .features, one row of
        # vln_bench.FEATURE_DIM per viewpoint (imagined ones where not visited yet).
        base = self.compat.score(instruction, candidates)
        return [s - self.weight * len(c) for s, c in zip(base, candidates)]


if __name__ == "__main__":
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else 24
    exp = vln_bench.Experiment("val_unseen", obs="pathdreamer", plan_steps=3, scorer=LengthPenalised())
    summary = exp.run(limit=limit, out="runs/examples/custom-scorer")
    print({k: round(v, 3) for k, v in summary.items()})
