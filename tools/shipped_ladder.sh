#!/usr/bin/env bash
# The learner ladder of what ships, on the current (kick-free) physics: every shipped dog
# (Strombom, CAD-SHEEP, the definitive study's networks nn:{noise}, the PPO actors
# ppo-noise-{noise}.pt, the learned dogs learned:{noise}), the PPO rungs on the Box actions
# (parametric and direct control, flock observation, potential reward; 3 runs of 2e6
# env-steps a cell, trained here), the lookahead oracle and the kinematic bound, on the
# ladder's 100 held-out seeds, both readings.  The heading-trained learned dog has the
# one cell it was trained for (heading, noise 0.5) in heading-trained/.
# The learners trained from scratch (GA under both protocols, CMA-ES, PPO's selector, 5
# runs each) are tools/learner_ladder.sh's, not re-run here.
# Usage: tools/shipped_ladder.sh [OUT]   (default results/experiments/learners-kickfree-2026-12-25)
# Training goes to runs/ladder-kf/ (untracked); each step resumes.  About 20 minutes for
# the 36 PPO runs (two at a time) and 15 for the tables on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
export SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy MPLBACKEND=Agg OPENBLAS_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
OUT=${1:-results/experiments/learners-kickfree-2026-12-25}
for kind in ppo-parametric ppo-velocity; do for reading in displacement heading; do
for run in 0 1 2; do for noise in 0.0 0.5 1.0; do
  echo "$reading $noise $run $kind"; done; done; done; done | xargs -P 2 -L 1 bash -c '
    out=runs/ladder-kf/$3-$0/run-$2
    [ -e "$out/noise-$1.pt" ] && exit 0
    mkdir -p "$out"
    '"$PY"' -m evolve.ppo --noise "$1" --noise-model "$0" --seed "$2" --steps 2000000 \
        --heldout 0 --action "${3#ppo-}" --observation flock --reward potential \
        --out "$out/tmp" > "$out/log-$1.txt" 2>&1
    for f in "$out"/tmp/*noise-"$1".*; do mv "$f" "$out/noise-$1.${f##*.}"; done'
$PY -m evolve.learners --out "$OUT" --readings displacement,heading --workers 2 --overwrite \
    --learner strombom=strombom --learner cadsheep=cadsheep --learner ga=nn:{noise} \
    --learner ppo=sb3:ppo-noise-{noise}.pt --learner learned=learned:{noise} \
    --learner ppo-parametric='sb3:runs/ladder-kf/ppo-parametric-{reading}/run-{run}/noise-{noise}.pt@3' \
    --learner ppo-velocity='sb3:runs/ladder-kf/ppo-velocity-{reading}/run-{run}/noise-{noise}.pt@3' \
    --learner lookahead=lookahead --learner bound=bound
$PY -m evolve.learners --out "$OUT/heading-trained" --readings heading --noise-levels 0.5 \
    --workers 2 --overwrite --learner learned-heading=learned:heading-0.5
