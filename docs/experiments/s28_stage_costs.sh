#!/usr/bin/env bash
# What each stage of a scoring call costs, on one thread: builds the `profile_workloads` and
# `planning_once` examples of `riskcore-bench` from HEAD and from HEAD with
# docs/experiments/s28_stage_costs.patch under each of its build flags (in one temporary git worktree;
# the checkout is not touched), then runs them one after the other, `rounds` times (default 1).
# The flags drop stages after they ran, so the results are wrong on purpose: the figures are times only.
#
#   bash docs/experiments/s28_stage_costs.sh [rounds]
#
#   full            the whole call
#   prep-only       no walk and no exact P (every track's live steps dropped after prepare_track)
#   prep-no-sort    prep-only without the sort of the live steps
#   prep-no-harm    prep-only without the harms (h = 1)
#   coarse-only     prep-only, and nothing after the coarse gate
#   no-prep         prepare_track returns at once: the per-candidate work alone
set -euo pipefail
rounds=${1:-1}
root=$(git rev-parse --show-toplevel)
patch=$root/docs/experiments/s28_stage_costs.patch
work=$(mktemp -d)
trap 'git -C "$root" worktree remove --force "$work/tree" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
git -C "$root" worktree add --quiet --detach "$work/tree" HEAD
git -C "$work/tree" apply "$patch"
variants=(full prep-only prep-no-sort prep-no-harm coarse-only no-prep)
flags=("" "S28_PREP_ONLY=1" "S28_PREP_ONLY=1 S28_NO_SORT=1" "S28_PREP_ONLY=1 S28_NO_HARM=1"
       "S28_PREP_ONLY=1 S28_COARSE_ONLY=1" "S28_NO_PREP=1")
for i in "${!variants[@]}"; do
  v=${variants[$i]}
  # A target folder per variant: option_env! is read at compile time, so the builds must not share one.
  (cd "$work/tree" && env ${flags[$i]} CARGO_TARGET_DIR="$root/target/experiments-$v" \
     cargo build --quiet --release -p riskcore-bench --example profile_workloads --example planning_once)
done
cd "$root/crates/riskcore-bench"  # the examples read the planning fixtures relative to it
for r in $(seq 1 "$rounds"); do
  for v in "${variants[@]}"; do
    echo "== round $r, $v"
    "$root/target/experiments-$v/release/examples/profile_workloads" 1
    "$root/target/experiments-$v/release/examples/planning_once" 5 1
  done
done
