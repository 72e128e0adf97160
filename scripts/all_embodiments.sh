#!/usr/bin/env bash
# The all-embodiment grid: every shipped method on every held-out embodiment, quick config, seeds 0-4.
#
#   scripts/all_embodiments.sh rewards   # the reward stage + stress metrics of every (method, embodiment, seed)
#   scripts/all_embodiments.sh rl        # the RL stage, seed 0 of every (method, embodiment), then seed 1, ...
#   scripts/all_embodiments.sh labels    # the label-budget and teacher studies (reward stages)
#   scripts/all_embodiments.sh extra     # the gt_dense_sac, xrlhf_1k and xrlhf_robust_no_restyle rows on MediumStick
#                                            # (RL), seed by seed
#   scripts/all_embodiments.sh robust    # xrlhf_robust on MediumStick: its reward stages (Table 1), then its
#                                            # RL stages, on one core beside its ablation (scripts/ablation.py)
#   scripts/all_embodiments.sh robust-rl # ... its reward and RL stages alone; `ablation`: the ablation alone
#   scripts/all_embodiments.sh dense     # the gt_dense_sac row alone (MediumStick, RL), one core
#   scripts/all_embodiments.sh row <m>   # method <m>'s MediumStick RL row alone, one core
#   scripts/all_embodiments.sh stop      # stop every running phase; the cells in flight are removed
#
# Resumable: rerun it and finished cells are skipped, killed RL runs resume from their checkpoints.
# Every finished cell is committed on its own (results, stress metrics, submissions and the
# rebuilt leaderboard). The cells run from a worktree of one fixed commit, so that work committed
# to this checkout while the grid runs never changes the code it reads: the seeds of one
# submission come from one method file. The reward stages run from $REWARDS_COMMIT (where they
# began); the RL stages and the extra rows from $RUN_COMMIT, whose leaderboard builder is the
# checkout's, so that each cell's rebuilt leaderboard is what CI's build makes (rebuild with
# `mqme-bench leaderboard build` after changing the builder). Results do not depend on which:
# tests/test_golden.py pins the numbers. Two cells at a time (one per core), each one thread.
set -euo pipefail
MAIN=$(cd "$(dirname "$0")/.." && pwd)
if [ "${1:-}" = stop ]; then
  # Each phase runs in its caller's process group (with any loop that started it): end the groups, then
  # any method process left. A cell in flight has written nothing to git yet: its untracked files under
  # the folders the grid fills (its lock included) are removed, then its empty folders (the RL runs'
  # checkpoints stay in the worktree, to resume).
  own=$(ps -o pgid= -p $$ | tr -d ' ')
  for pgid in $(ps -eo pgid=,args= | awk -v own="$own" '/all_embodiments[.]sh/ && $1 != own {print $1}' | sort -u); do
    kill -TERM -- "-$pgid" 2>/dev/null || true
  done
  sleep 3
  pkill -TERM -f "mqme-(grid|run)-worktree" || true
  sleep 2
  grid_folders=("$MAIN/leaderboard/results" "$MAIN/leaderboard/label-study" "$MAIN/leaderboard/ablation")
  git -C "$MAIN" ls-files -z --others -- "${grid_folders[@]}" \
    | xargs -0 -r -I{} sh -c 'echo "removed (cell in flight): $1"; rm -f "$1"' _ "$MAIN/{}"
  find "${grid_folders[@]}" -mindepth 1 -type d -empty -delete 2>/dev/null || true
  exit 0
fi
# Both hold every method file byte for byte as the MediumStick submissions' (879001f began the reward stages),
# plus gt_dense_sac.py, xrlhf_robust.py (frozen from 443af99 on), label_study.py and ablation.py. RUN_COMMIT
# moved from 443af99 to b217c73 (algorithms/ unchanged between them) for the leaderboard's claims section and
# the xrlhf_robust_no_restyle method spec, then to d73982b (algorithms/ unchanged) for the leaderboard builder
# that shows the label studies' figures, then to 57d9356 (algorithms/ unchanged) for the page whose tables fit
# the screen, then to e4fd45b and 9527bf1 (algorithms/ unchanged) for the runs-so-far table and a page that fits a
# laptop, then to 962b0bb (algorithms/ unchanged) for each embodiment's ceiling in the reference scores: every
# cell's rebuilt leaderboard is then what CI builds.
REWARDS_COMMIT=${REWARDS_COMMIT:-443af998058e43667991a0cc330facd698268a7c}
RUN_COMMIT=${RUN_COMMIT:-962b0bb152d57e0b263b31c0cbdaa9e07962aa45}
PYTHON=${PYTHON:-python}
if [ "${1:-}" = rewards ]; then
  GRID_COMMIT=$REWARDS_COMMIT WT=${GRID_WORKTREE:-$(dirname "$MAIN")/mqme-grid-worktree}
else
  GRID_COMMIT=$RUN_COMMIT WT=${RUN_WORKTREE:-$(dirname "$MAIN")/mqme-run-worktree}
fi
if [ ! -d "$WT" ]; then
  git -C "$MAIN" worktree prune  # a worktree folder removed since is no longer registered
  git -C "$MAIN" worktree add --detach "$WT" "$GRID_COMMIT"
fi
if [ "$(git -C "$WT" rev-parse HEAD)" != "$(git -C "$MAIN" rev-parse "$GRID_COMMIT")" ]; then
  # A worktree left at an earlier commit moves on only if no method file differs (the seeds of one submission
  # come from one file) and nothing tracked is changed there; its untracked run folders (checkpoints) stay.
  git -C "$WT" diff --quiet HEAD "$GRID_COMMIT" -- algorithms/ \
    || { echo "$WT is not at $GRID_COMMIT, and its method files differ from that commit's" >&2; exit 1; }
  [ -z "$(git -C "$WT" status --porcelain --untracked-files=no)" ] \
    || { echo "$WT has changed tracked files: not moved to $GRID_COMMIT" >&2; exit 1; }
  echo "moving $WT from $(git -C "$WT" rev-parse --short HEAD) to $GRID_COMMIT (the same method files)"
  git -C "$WT" checkout -q --detach "$GRID_COMMIT"
fi
WT_SCRIPTS=$WT/scripts  # the worktree's own scripts: in leaderboard/ at commits before scripts/ held them
[ -d "$WT_SCRIPTS" ] || WT_SCRIPTS=$WT/leaderboard
export WT WT_SCRIPTS MAIN PYTHONPATH=$WT MQME_GRID_ROOT=$MAIN/leaderboard/results
LEARNED=(xirl xirl_mixed goal_classifier xrlhf xprefs xtriplets xirl_buckets xrlhf_robust)
NULL_ROWS=(pixel_distance nearest_goal untrained_distance untrained_scalar)
HOLDOUTS=(gripper shortstick longstick)

for dataset in mqme-sweep-v0 mqme-sweep-expert-v0 mqme-sweep-nearmiss-v0; do
  "$PYTHON" -m mqme_bench.cli dataset build "$dataset" >/dev/null
done

rewards_cell() {  # seed, held-out embodiment, method: the reward stage, its stress metrics, the README's tables
  "$PYTHON" "$WT_SCRIPTS/reward_grid.py" --root "$MQME_GRID_ROOT" --embodiment "$2" --seeds "$1" \
    --methods "$3" --jobs 1 --commit
  "$PYTHON" "$WT_SCRIPTS/stress_metrics.py" --root "$MQME_GRID_ROOT" --methods "$3" --embodiment "$2" \
    --seed "$1" --commit
  flock "$MAIN/.git/mqme-readme.lock" bash -c readme_tables
}
readme_tables() {  # the README's reward tables and the label-study figures follow each cell: tests hold them to
  # the committed results
  PYTHONPATH=$MAIN "$PYTHON" "$MAIN/scripts/reward_table.py" --readme "$MAIN/README.md" >/dev/null  # the checkout's code
  PYTHONPATH=$MAIN "$PYTHON" "$MAIN/scripts/label_study.py" --plot >/dev/null
  git -C "$MAIN" commit -q --only -m "README, docs/methods.md: the reward tables with the grid's newest cells" \
    -- README.md docs/methods.md leaderboard/label-study/budget.png leaderboard/label-study/teacher.png \
    >/dev/null 2>&1 || true
}
export -f rewards_cell readme_tables
export PYTHON

case "${1:-}" in
  rewards)
    # One cell per line, seed-major so that seed 0 of every (method, embodiment) lands first. A cell whose
    # stress metrics (its last file) are committed is done: left out here, it costs nothing on a rerun.
    for seed in 0 1 2 3 4; do
      for emb in "${HOLDOUTS[@]}"; do
        for method in "${LEARNED[@]}" "${NULL_ROWS[@]}"; do
          git -C "$MAIN" ls-files --error-unmatch "$MQME_GRID_ROOT/$method/$emb/quick/seed$seed/stress.json" \
            >/dev/null 2>&1 || echo "$seed $emb $method"
        done
      done
    done | xargs -P 2 -L 1 bash -c 'rewards_cell "$@"' _
    ;;
  rl)
    for seed in 0 1 2 3 4; do
      "$PYTHON" -m mqme_bench.cli sweep --repo "$WT" --methods "$(IFS=,; echo "${LEARNED[*]}")" \
        --holdout "$(IFS=,; echo "${HOLDOUTS[*]}")" --seeds "$seed" --config quick --jobs 2 \
        --submissions "$MAIN/leaderboard/submissions" --runs "$WT/runs" --reuse-rewards "$MQME_GRID_ROOT" \
        --rebuild "$MAIN/leaderboard" --commit
      flock "$MAIN/.git/mqme-readme.lock" bash -c readme_tables  # the RL numbers of the docs
    done
    ;;
  labels)
    "$PYTHON" "$WT_SCRIPTS/label_study.py" --root "$MAIN/leaderboard/label-study" --study budget --jobs 2 --commit
    "$PYTHON" "$WT_SCRIPTS/label_study.py" --root "$MAIN/leaderboard/label-study" --study teacher --jobs 2 --commit
    flock "$MAIN/.git/mqme-readme.lock" bash -c readme_tables
    ;;
  extra)
    for seed in 0 1 2 3 4; do
      "$PYTHON" -m mqme_bench.cli sweep --repo "$WT" --methods gt_dense_sac,xrlhf_1k,xrlhf_robust_no_restyle \
        --holdout mediumstick \
        --seeds "$seed" --config quick --jobs 2 --submissions "$MAIN/leaderboard/submissions" --runs "$WT/runs" \
        --rebuild "$MAIN/leaderboard" --commit
      flock "$MAIN/.git/mqme-readme.lock" bash -c readme_tables  # the RL numbers of the docs
    done
    ;;
  robust|robust-rl|ablation)
    # robust-rl (one core): the reward stages (Table 1's row), then the RL stages; ablation (the other core):
    # the ablation's reward stages; robust: both at once.
    if [ "$1" != ablation ]; then
      {
        for seed in 0 1 2 3 4; do echo "$seed mediumstick xrlhf_robust"; done | xargs -P 1 -L 1 bash -c 'rewards_cell "$@"' _
        "$PYTHON" -m mqme_bench.cli sweep --repo "$WT" --methods xrlhf_robust --holdout mediumstick --seeds 0-4 \
          --config quick --jobs 1 --submissions "$MAIN/leaderboard/submissions" --runs "$WT/runs" \
          --reuse-rewards "$MQME_GRID_ROOT" --rebuild "$MAIN/leaderboard" --commit
        flock "$MAIN/.git/mqme-readme.lock" bash -c readme_tables  # the RL numbers of the docs
      } &
    fi
    if [ "$1" != robust-rl ]; then
      "$PYTHON" "$WT_SCRIPTS/ablation.py" --root "$MAIN/leaderboard/ablation" --jobs 1 --commit \
        --variants no-restyle,random-shapes,consistency-0.1,temporal-0.5,grey
    fi
    wait
    ;;
  dense|row)  # one MediumStick RL row alone, one core: gt_dense_sac, or the method named after `row`
    method=gt_dense_sac
    [ "$1" = dense ] || method=${2:?"usage: $0 row <method>"}
    "$PYTHON" -m mqme_bench.cli sweep --repo "$WT" --methods "$method" --holdout mediumstick --seeds 0-4 \
      --config quick --jobs 1 --submissions "$MAIN/leaderboard/submissions" --runs "$WT/runs" \
      --rebuild "$MAIN/leaderboard" --commit
    flock "$MAIN/.git/mqme-readme.lock" bash -c readme_tables  # the RL numbers of the docs
    ;;
  *)
    echo "usage: $0 rewards|labels|rl|extra|robust|robust-rl|ablation|dense|row <method>|stop" >&2
    exit 2
    ;;
esac
