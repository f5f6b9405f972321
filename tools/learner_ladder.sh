#!/usr/bin/env bash
# The learner ladder of docs/RESULTS.md ("The learner ladder"), from nothing: trains every
# learner (5 runs per level and reading), then evaluates every rung on the same held-out
# seeds.  Usage: tools/learner_ladder.sh [READINGS...]   (default: displacement heading)
# Under displacement it also runs the definitive study (results/studies/protocol-v2-2026-12-21, ~27 minutes) when
# its job files are missing.
# Training goes to runs/ladder/ (untracked), the tables to results/experiments/learners-2026-12-17/.  Each step
# resumes: run it again after an interruption.  About 50 minutes per reading on 2 cores,
# and about 12 more for the two direct-control PPO rungs (30 runs of 2e6 env-steps a
# reading, two at a time, at the 36,000-59,000 env-steps/s `evolve-ppo --bench` gives
# them), plus the oracle's ladder (run last, ~8 minutes on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
export SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy MPLBACKEND=Agg OPENBLAS_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
READINGS=("${@:-displacement heading}")
read -r -a READINGS <<< "${READINGS[*]}"
LEVELS=0,0.5,1.0
L=(--noise-levels "$LEVELS" --runs 5 --workers 2 --no-figures)
resume() { { [ -d "$1/jobs" ] || [ -e "$1/sweep.json" ]; } && echo --resume || true; }
for reading in "${READINGS[@]}"; do
  # the GA under the project's protocol (results/studies/ga-protocol-2026-12-14's settings), under the paper's
  # (flat selection, E = 2, the fittest of the last generation), and CMA-ES
  $PY -m evolve.sweep "${L[@]}" --noise-model "$reading" --episodes-per-eval 4 \
      --out "runs/ladder/ga-$reading" $(resume "runs/ladder/ga-$reading")
  $PY -m evolve.sweep "${L[@]}" --noise-model "$reading" --episodes-per-eval 2 \
      --racing-stages 1 --validation-episodes 0 \
      --out "runs/ladder/gapaper-$reading" $(resume "runs/ladder/gapaper-$reading")
  $PY -m evolve.sweep "${L[@]}" --noise-model "$reading" --episodes-per-eval 4 \
      --algorithm cmaes --out "runs/ladder/cmaes-$reading" $(resume "runs/ladder/cmaes-$reading")
  # PPO: 2e6 world steps per run, seeds 0..4, two at a time; the selector (ppo), and on
  # the flock observation with the potential reward the parametric action (ppo-parametric)
  # and direct control (ppo-velocity)
  for kind in ppo ppo-parametric ppo-velocity; do
  for run in 0 1 2 3 4; do for noise in 0.0 0.5 1.0; do
    echo "$reading $noise $run $kind"; done; done; done | xargs -P 2 -L 1 bash -c '
      out=runs/ladder/$3-$0/run-$2
      [ -e "$out/noise-$1.pt" ] && exit 0
      case $3 in
        ppo) extra=() ;;
        ppo-*) extra=(--action "${3#ppo-}" --observation flock --reward potential) ;;
      esac
      mkdir -p "$out"
      '"$PY"' -m evolve.ppo --noise "$1" --noise-model "$0" --seed "$2" --steps 2000000 \
          --heldout 0 "${extra[@]}" --out "$out/tmp" > "$out/log-$1.txt" 2>&1
      for f in "$out"/tmp/*noise-"$1".*; do mv "$f" "$out/noise-$1.${f##*.}"; done'
done
IFS=,; readings="${READINGS[*]}"; unset IFS
for reading in "${READINGS[@]}"; do
  # displacement's table is results/experiments/learners-2026-12-17/, any other reading's results/experiments/learners-2026-12-17/READING/;
  # under displacement the definitive study's networks (results/studies/protocol-v2-2026-12-21) are a rung too
  out=results/experiments/learners-2026-12-17; seeded=()
  if [ "$reading" = displacement ]; then
    $PY -m evolve.sweep --algorithm cmaes --start strombom --sigma 0.05 --population 8 \
        --generations 4 --episodes-per-eval 10 --racing-stages 1 --validation-episodes 40 \
        --validation-scope final --validation-candidates 1 --eval-episodes 200 --workers 2 \
        --out results/studies/protocol-v2-2026-12-21 $(resume results/studies/protocol-v2-2026-12-21)
    seeded=(--learner 'cmaes-seeded=sweep:results/studies/protocol-v2-2026-12-21@10')
  else
    out="results/experiments/learners-2026-12-17/$reading"
  fi
  $PY -m evolve.learners --out "$out" --readings "$reading" --workers 2 --overwrite \
      --learner strombom=strombom --learner cadsheep=cadsheep \
      --learner ga-paper='sweep:runs/ladder/gapaper-{reading}@5' \
      --learner ga-project='sweep:runs/ladder/ga-{reading}@5' \
      --learner cmaes='sweep:runs/ladder/cmaes-{reading}@5' \
      --learner ppo='sb3:runs/ladder/ppo-{reading}/run-{run}/noise-{noise}.pt@5' \
      --learner ppo-parametric='sb3:runs/ladder/ppo-parametric-{reading}/run-{run}/noise-{noise}.pt@5' \
      --learner ppo-velocity='sb3:runs/ladder/ppo-velocity-{reading}/run-{run}/noise-{noise}.pt@5' \
      "${seeded[@]}" --learner bound=bound
done
# the oracle costs ~60 batched env-steps per env-step: its own ladder (~8 min on 2 cores)
$PY -m evolve.learners --out results/experiments/learners-2026-12-17/oracle --readings "$readings" --episodes 100 \
    --workers 2 --overwrite --learner lookahead=lookahead --learner strombom=strombom \
    --learner cadsheep=cadsheep --learner bound=bound
