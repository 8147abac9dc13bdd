#!/usr/bin/env bash
# The main job of gap-stack (docs/DEMO.md), run by `./run demo` after the build:
#   1. validate every launch file;
#   2. collect demonstrations of one task with the scripted expert (gap-collect: gap-sim +
#      gap-servo + gap-expert in one process, lockstep, LCM logs);
#   3. turn the logs into a dataset (gap-train dataset);
#   4. estimate motion-transition phases: CPD + LSTM rho, with a plot (gap-train phases);
#   5. train `vision`, `concat` and `gap` policies, preset cpu-small (gap-train policy);
#   6. evaluate them in and out of distribution (gap-eval), print the table.
# Options: --quick (CI-sized, a few minutes), --task T, --episodes N, --epochs E,
#          --eval-episodes N, --out DIR (default out/demo, or out/demo-quick with --quick).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BIN=$(cd "${BUILD_DIR:-$ROOT/build}/bin" && pwd)
QUICK=0
TASK=pick_place
EPISODES=50
EPOCHS=30
EVAL_EPISODES=20
METHODS=(vision concat gap)
OUT=
while [[ $# -gt 0 ]]; do
  case $1 in
    --quick) QUICK=1 ;;
    --task) TASK=$2; shift ;;
    --episodes) EPISODES=$2; shift ;;
    --epochs) EPOCHS=$2; shift ;;
    --eval-episodes) EVAL_EPISODES=$2; shift ;;
    --out) OUT=$2; shift ;;
    -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "demo: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
if [[ $QUICK == 1 ]]; then
  EPISODES=6; EPOCHS=2; EVAL_EPISODES=2
  OUT=${OUT:-$ROOT/out/demo-quick}
  TRAIN_EXTRA=(--max-steps-per-epoch 4 --batch 16)
  PHASE_EXTRA=(--epochs 30)
else
  OUT=${OUT:-$ROOT/out/demo}
  TRAIN_EXTRA=(--batch 64)
  PHASE_EXTRA=()
fi
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
START=$(date +%s)
# libgomp threads that spin while they wait collapse when anything else runs on the cores
# (measured on 2 cores under load 4-5: 41-68 samples/s spinning, 161-226 passive).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
step() { printf '\n\033[1m== [%4ds] %s\033[0m\n' "$(( $(date +%s) - START ))" "$*"; }
cd "$ROOT"

step "1. launch files"
for f in launch/*.toml; do "$BIN/gap-launch" --check "$f"; done

step "2. collect $EPISODES demonstrations of '$TASK' with the scripted expert (lockstep, in-process)"
rm -rf "$OUT/demos"
"$BIN/gap-collect" --task "$TASK" --episodes "$EPISODES" --out "$OUT/demos" --seed 1

step "3. dataset from the LCM logs"
"$BIN/gap-train" dataset --logs "$OUT/demos" --out "$OUT/dataset" --no-progress

step "4. motion-transition phases: change point detection + LSTM rho"
"$BIN/gap-train" phases --data "$OUT/dataset" --plot 0 "${PHASE_EXTRA[@]}"

for method in "${METHODS[@]}"; do
  step "5. train '$method' (cpu-small, $EPOCHS epochs)"
  "$BIN/gap-train" policy --data "$OUT/dataset" --method "$method" --preset cpu-small --epochs "$EPOCHS" \
    --out "$OUT/$method.ckpt" --phase-model "$OUT/dataset/phase_model.bin" --no-progress "${TRAIN_EXTRA[@]}"
done

POLICIES=$(printf "$OUT/%s.ckpt," "${METHODS[@]}")
for placement in id ood; do
  step "6. evaluate ${METHODS[*]}, placement '$placement' ($EVAL_EPISODES rollouts each)"
  "$BIN/gap-eval" --policy "${POLICIES%,}" --task "$TASK" --episodes "$EVAL_EPISODES" \
    --seeds 1 --placement "$placement" --out "$OUT/eval-$placement"
done

step "done in $(( $(date +%s) - START )) s"
cat "$OUT/eval-id/results.md" "$OUT/eval-ood/results.md" > "$OUT/results.md"
cat "$OUT/results.md"
cat <<MSG

Where things are (under $OUT):
  demos/            LCM logs of the demonstrations (lcm-logplayer, gap-train) + summary.json
  dataset/          the dataset (docs/dataset-format.md); phase_model.bin: the rho LSTM
  dataset/*.png     rho over an episode with the CPD indices and expert phase switches
  vision.ckpt, concat.ckpt, gap.ckpt   checkpoints; *.ckpt.png loss and gradient curves, *.ckpt.jsonl diagnostics
  eval-id/, eval-ood/            results.json and results.md per placement
  results.md        both tables
Run a policy live: build/bin/gap-launch launch/sim-policy.toml (edit its --checkpoint).
MSG
