#!/bin/bash
# The "Families of layouts" measurement of docs/worlds.md: generate a layout family, run the default
# pipeline on it (model seed 11), evaluate the floor and the model agents on both splits, print a
# summary with paired ratios against bayes. Every command is a default `mtrlx` command; episodes per
# run are the arguments (CPU-bound: mtrl-bayes on unseen layouts is the slow one).
#   bash benchmarks/layout_family.sh [OUT=runs/layout_family] [N=200] [N_MB_TRAIN=100] [N_MB_TEST=20]
set -euo pipefail
OUT=${1:-runs/layout_family}; N=${2:-200}; NMB=${3:-100}; NMBT=${4:-20}
W=$OUT/lay24; R=$OUT/runs; O=$OUT/episodes
mkdir -p "$O"
mtrlx worlds generate --layouts 24 --test 6 --seed 11 --out "$W" --force
/usr/bin/time -f "collect cpu %U s wall %e s maxrss %M KB" mtrlx collect --world "$W" --seed 11 --runs "$R"
/usr/bin/time -f "train-vae cpu %U s wall %e s maxrss %M KB" mtrlx train-vae --world "$W" --seed 11 --runs "$R"
ev() { # agent split episodes [timeout]
  echo "== $1 $2 N=$3"
  /usr/bin/time -f "cpu %U s wall %e s maxrss %M KB" timeout "${4:-900}" mtrlx evaluate --agent "$1" --world "$W" \
    --split "$2" --episodes "$3" --batch-size "$3" --seed 11 --runs "$R" --out "$O/$1__$2__n$3.csv" || echo "$1 $2: stopped"
}
for s in test train; do for a in oracle bayes mtrl-info; do ev $a $s "$N"; done; done
ev mtrl-bayes train "$NMB" 300
ev mtrl-bayes test "$NMBT" 420
python - "$O" <<'PY'
import sys, glob, pandas as pd, numpy as np
runs = {}
for f in sorted(glob.glob(sys.argv[1] + "/*.csv")):
    d = pd.read_csv(f); runs[(d.agent[0], d.split[0])] = d
for (a, s), d in sorted(runs.items()):
    b = runs.get(("bayes", s)); line = f"{a:11s} {s:5s} n={len(d):3d} success={(d.outcome == 'success').mean():.3f} length={d.steps.mean():.2f}"
    if "fallback" in d: line += f" fallback={d.fallback.mean():.3f}"
    if b is not None and a != "bayes":
        m = d.merge(b, on="episode", suffixes=("", "_b")); diff = m.steps - m.steps_b
        line += f" x bayes {m.steps.mean() / m.steps_b.mean():.3f} (paired diff {diff.mean():.2f} +- {1.96 * diff.std(ddof=1) / np.sqrt(len(m)):.2f}, n={len(m)})"
    print(line)
PY
