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
# Resumable: rerun it and finished cells are skipped (a phase with none left runs nothing), killed RL runs resume
# from their checkpoints.
# Every finished cell is committed on its own: its results, stress metrics or submission, the rebuilt
# leaderboard and the docs built from them, so that every commit is one CI rebuilds byte for byte. The
# cells run from a worktree of one fixed commit, so that work committed to this checkout while the grid
# runs never changes the code it reads: the seeds of one submission come from one method file. The
# reward stages run from $REWARDS_COMMIT (where they began); the RL stages and the extra rows from
# $RUN_COMMIT. The leaderboard and the docs of each commit are built by the code of the checkout's HEAD
# (a third worktree, $DOCS_WORKTREE, moved to HEAD before each build), so that they are what CI builds
# from that commit and nothing uncommitted in the checkout reaches them. Results do not depend on which
# commit ran them: tests/test_golden.py pins the numbers. Two cells at a time (one per core), each one
# thread.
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
at_head() {  # the docs worktree at the checkout's HEAD: the code that builds the leaderboard and the docs
  [ -d "$DOCS_WT" ] || { git -C "$MAIN" worktree prune; git -C "$MAIN" worktree add -q --detach "$DOCS_WT" HEAD; }
  git -C "$DOCS_WT" checkout -q --detach "$(git -C "$MAIN" rev-parse HEAD)"
}
refresh_docs() {  # the README's tables, docs/methods.md and the label-study figures, from the checkout's results
  at_head
  PYTHONPATH=$DOCS_WT "$PYTHON" "$DOCS_WT/scripts/reward_table.py" --root "$MAIN/leaderboard/results" \
    --readme "$MAIN/README.md" >/dev/null
  PYTHONPATH=$DOCS_WT "$PYTHON" "$DOCS_WT/scripts/label_study.py" --root "$MAIN/leaderboard/label-study" --plot \
    >/dev/null
}
DOCS="README.md docs/methods.md leaderboard/label-study/budget.png leaderboard/label-study/teacher.png"
readme_tables() {  # the docs follow each reward cell: tests hold them to the committed results
  refresh_docs
  git -C "$MAIN" commit -q --only -m "README, docs/methods.md: the reward tables with the grid's newest cells" \
    -- $DOCS >/dev/null 2>&1 || true
}
sac_cell() {  # seed, held-out embodiment, method: one SAC run (its reward from $REUSE_REWARDS if set), filed
  # The sweep files the run in a staging folder of the worktree; file_sac_cell then moves it into the
  # submissions, rebuilds the leaderboard and the docs and commits them together, holding the docs' lock,
  # so that every commit's leaderboard and README are what CI rebuilds from that commit's submissions
  # (the other core's run, filed meanwhile, waits in its own staging folder).
  local name="$3__$2__quick" stage="$WT/staging/$3__$2__quick__seed$1"
  if [ ! -f "$MAIN/leaderboard/submissions/$name/seed$1/result.json" ]; then  # else moved, not yet committed
    mkdir -p "$stage/$name"
    [ ! -f "$MAIN/leaderboard/submissions/$name/manifest.json" ] \
      || cp "$MAIN/leaderboard/submissions/$name/manifest.json" "$stage/$name/"  # its method file is checked
    (cd "$WT" && "$PYTHON" -m mqme_bench.cli sweep --repo "$WT" --methods "$3" --holdout "$2" --seeds "$1" \
      --config quick --jobs 1 --submissions "$stage" --runs "$WT/runs" \
      ${REUSE_REWARDS:+--reuse-rewards "$REUSE_REWARDS"}) || return 0  # a failed run: the sweep reports it
    [ -f "$stage/$name/seed$1/result.json" ] || return 0
  fi
  flock "$MAIN/.git/mqme-readme.lock" bash -c 'file_sac_cell "$@"' _ "$@"
}
file_sac_cell() {  # seed, held-out embodiment, method
  local name="$3__$2__quick" stage="$WT/staging/$3__$2__quick__seed$1" board=$MAIN/leaderboard
  mkdir -p "$board/submissions/$name"
  [ -f "$board/submissions/$name/manifest.json" ] || cp "$stage/$name/manifest.json" "$board/submissions/$name/"
  [ ! -d "$stage/$name/seed$1" ] || mv "$stage/$name/seed$1" "$board/submissions/$name/"
  rm -rf "$stage"
  at_head
  (cd "$DOCS_WT" && PYTHONPATH=$DOCS_WT "$PYTHON" -m mqme_bench.cli leaderboard build \
    --submissions "$board/submissions" --out "$board" >/dev/null) || echo "leaderboard not rebuilt after $name seed $1" >&2
  refresh_docs
  local paths=("leaderboard/submissions/$name" leaderboard/README.md leaderboard/index.html leaderboard/scores.csv
               leaderboard/plots $DOCS)
  for _ in $(seq 60); do  # another git process may hold the index for a moment
    git -C "$MAIN" add -A -- "${paths[@]}" 2>/dev/null \
      && git -C "$MAIN" commit -q --only -m "Leaderboard sweep: $3 seed $1 (quick, held-out $2)" -- "${paths[@]}" \
      && return 0
    sleep 5
  done
  echo "could not commit $name seed $1" >&2
}
sac_cells() {  # lines "seed embodiment method" on stdin: those not committed, $1 at a time
  local jobs=$1
  while read -r seed emb method; do
    git -C "$MAIN" ls-files --error-unmatch "$MAIN/leaderboard/submissions/${method}__${emb}__quick/seed$seed/result.json" \
      >/dev/null 2>&1 || echo "$seed $emb $method"
  done | xargs -r -P "$jobs" -L 1 bash -c 'sac_cell "$@"' _
}
export -f rewards_cell at_head refresh_docs readme_tables sac_cell file_sac_cell
export PYTHON DOCS REUSE_REWARDS= DOCS_WT=${DOCS_WORKTREE:-$(dirname "$MAIN")/mqme-docs-worktree}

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
    done | xargs -r -P 2 -L 1 bash -c 'rewards_cell "$@"' _
    ;;
  rl)
    # Seed-major: seed 0 of every (method, embodiment), then seed 1, ...; each run committed as it lands.
    for seed in 0 1 2 3 4; do
      for method in "${LEARNED[@]}"; do
        for emb in "${HOLDOUTS[@]}"; do echo "$seed $emb $method"; done
      done
    done | REUSE_REWARDS=$MQME_GRID_ROOT sac_cells 2
    ;;
  labels)
    "$PYTHON" "$WT_SCRIPTS/label_study.py" --root "$MAIN/leaderboard/label-study" --study budget --jobs 2 --commit
    "$PYTHON" "$WT_SCRIPTS/label_study.py" --root "$MAIN/leaderboard/label-study" --study teacher --jobs 2 --commit
    flock "$MAIN/.git/mqme-readme.lock" bash -c readme_tables
    ;;
  extra)
    for seed in 0 1 2 3 4; do
      for method in gt_dense_sac xrlhf_1k xrlhf_robust_no_restyle; do echo "$seed mediumstick $method"; done
    done | sac_cells 2
    ;;
  robust|robust-rl|ablation)
    # robust-rl (one core): the reward stages (Table 1's row), then the RL stages; ablation (the other core):
    # the ablation's reward stages; robust: both at once.
    if [ "$1" != ablation ]; then
      {
        for seed in 0 1 2 3 4; do echo "$seed mediumstick xrlhf_robust"; done | xargs -r -P 1 -L 1 bash -c 'rewards_cell "$@"' _
        for seed in 0 1 2 3 4; do echo "$seed mediumstick xrlhf_robust"; done | REUSE_REWARDS=$MQME_GRID_ROOT sac_cells 1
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
    for seed in 0 1 2 3 4; do echo "$seed mediumstick $method"; done | sac_cells 1
    ;;
  *)
    echo "usage: $0 rewards|labels|rl|extra|robust|robust-rl|ablation|dense|row <method>|stop" >&2
    exit 2
    ;;
esac
