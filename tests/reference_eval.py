#!/usr/bin/env python3
"""An independent implementation of the R2R metrics, for cross-checking `vln-bench eval`.

Written from the definitions (not from the Rust code): graphs from the connectivity files
(edges between included viewpoints marked unobstructed in either direction, Euclidean
weights), Dijkstra with heapq, and the metrics NE, oracle error, SR, OSR, SPL, TL, nDTW,
sDTW and CLS. Prints one CSV row per prediction (the columns of `--per-episode`) and a
final JSON summary line prefixed with "summary ".

usage: reference_eval.py DATA_DIR SPLIT PREDICTIONS.json
"""
import heapq
import json
import math
import sys


def load_graph(data_dir, scan):
    with open(f"{data_dir}/connectivity/{scan}_connectivity.json") as f:
        items = json.load(f)
    pos = {}
    adj = {}
    for it in items:
        if it["included"]:
            p = it["pose"]
            pos[it["image_id"]] = (p[3], p[7], p[11])
            adj[it["image_id"]] = {}
    for it in items:
        if not it["included"]:
            continue
        a = it["image_id"]
        for j, ok in enumerate(it["unobstructed"]):
            b = items[j]["image_id"]
            if ok and items[j]["included"] and a != b:
                w = math.dist(pos[a], pos[b])
                adj[a][b] = w
                adj[b][a] = w
    return adj


class Distances:
    def __init__(self, adj):
        self.adj = adj
        self.rows = {}

    def __call__(self, a, b):
        if a not in self.rows:
            dist = {a: 0.0}
            heap = [(0.0, a)]
            done = set()
            while heap:
                d, u = heapq.heappop(heap)
                if u in done:
                    continue
                done.add(u)
                for v, w in self.adj[u].items():
                    nd = d + w
                    if nd < dist.get(v, math.inf):
                        dist[v] = nd
                        heapq.heappush(heap, (nd, v))
            self.rows[a] = dist
        return self.rows[a].get(b, math.inf)


def metrics(dist, ref, traj):
    nodes = []
    for v in traj:
        if not nodes or nodes[-1] != v:
            nodes.append(v)
    goal = ref[-1]
    ne = dist(nodes[-1], goal)
    oe = min(dist(n, goal) for n in nodes)
    tl = sum(dist(a, b) for a, b in zip(nodes, nodes[1:]))
    sr = 1.0 if ne < 3.0 else 0.0
    osr = 1.0 if oe < 3.0 else 0.0
    d0 = dist(ref[0], goal)
    spl = sr * d0 / max(tl, d0)
    # DTW
    n, m = len(ref), len(nodes)
    table = [[math.inf] * (m + 1) for _ in range(n + 1)]
    table[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            c = dist(ref[i - 1], nodes[j - 1])
            table[i][j] = c + min(table[i - 1][j], table[i][j - 1], table[i - 1][j - 1])
    ndtw = math.exp(-table[n][m] / (3.0 * n))
    sdtw = ndtw if ne <= 3.0 else 0.0
    pc = sum(math.exp(-min(dist(r, p) for p in nodes) / 3.0) for r in ref) / n
    pl = sum(dist(a, b) for a, b in zip(ref, ref[1:]))
    epl = pc * pl
    cls = 0.0 if epl == 0 and tl == 0 else pc * epl / (epl + abs(epl - tl))
    return [ne, oe, sr, osr, spl, tl, ndtw, sdtw, cls]


def main():
    data_dir, split, pred_file = sys.argv[1:4]
    with open(f"{data_dir}/R2R/R2R_{split}.json") as f:
        paths = json.load(f)
    by_id = {}
    for p in paths:
        for k in range(len(p["instructions"])):
            by_id[f"{p['path_id']}_{k}"] = p
    with open(pred_file) as f:
        preds = json.load(f)
    graphs = {}
    rows = []
    print("instr_id,nav_error,oracle_error,success,oracle_success,spl,length,ndtw,sdtw,cls")
    for pred in preds:
        p = by_id[pred["instr_id"]]
        if p["scan"] not in graphs:
            graphs[p["scan"]] = Distances(load_graph(data_dir, p["scan"]))
        m = metrics(graphs[p["scan"]], p["path"], [s[0] for s in pred["trajectory"]])
        rows.append(m)
        print(pred["instr_id"] + "," + ",".join(repr(x) for x in m))
    keys = ["nav_error", "oracle_error", "success_rate", "oracle_success_rate", "spl",
            "length", "ndtw", "sdtw", "cls"]
    summary = {"episodes": len(rows)}
    for i, k in enumerate(keys):
        summary[k] = sum(r[i] for r in rows) / len(rows)
    print("summary " + json.dumps(summary))


if __name__ == "__main__":
    main()
