#!/usr/bin/env bash
# The leaderboard's first table: the quick config, every method over seeds 0-4 on held-out MediumStick,
# then the random and ground-truth reference rows of the other three embodiments. Resumable: rerun it and
# the sweep skips what leaderboard/submissions/ already holds and resumes killed runs from runs/.
# Each finished run is committed on its own, with the rebuilt table. Two runs at a time (one per core).
set -euo pipefail
cd "$(dirname "$0")/.."
mqme-bench sweep --methods random,gt_sac,xrlhf,xprefs,xtriplets,xirl,xirl_buckets,goal_classifier,xirl_mixed \
  --seeds 0-4 --holdout mediumstick --config quick --jobs 2 \
  --reuse-rewards leaderboard/results --rebuild leaderboard --commit
mqme-bench sweep --methods random,gt_sac --seeds 0-4 --holdout gripper,shortstick,longstick --config quick --jobs 2 \
  --rebuild leaderboard --commit
