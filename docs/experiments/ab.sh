#!/usr/bin/env bash
# A/B of the risk core against one experimental patch of this folder, on one thread, interleaved:
#
#   bash docs/experiments/ab.sh docs/experiments/s21_early_exit_series.patch [rounds]
#
# Builds the `count_exact`, `profile_workloads` and `planning_once` examples of `riskcore-bench` from
# HEAD and from HEAD with the patch applied (in temporary git worktrees; the checkout is not touched),
# prints both builds' work counts, then runs the two timing examples `rounds` times (default 3), base
# and variant alternating, so that the machine's drifts hit both alike. Compare the medians of a
# round with each other, not across machines. The patches here are the experiments of
# benches/README.md "Which targets are missed, and why" (s21_without_max_prob.patch changes the
# results on purpose: it counts work, it is no candidate for main).
set -euo pipefail
patch=$(realpath "$1")
rounds=${2:-3}
root=$(git rev-parse --show-toplevel)
work=$(mktemp -d)
trap 'git -C "$root" worktree remove --force "$work/base" >/dev/null 2>&1 || true;
      git -C "$root" worktree remove --force "$work/variant" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target/experiments}
for v in base variant; do
  git -C "$root" worktree add --quiet --detach "$work/$v" HEAD
  if [ "$v" = variant ]; then git -C "$work/$v" apply "$patch"; fi
  (cd "$work/$v" && cargo build --quiet --release -p riskcore-bench \
     --example count_exact --example profile_workloads --example planning_once)
  mkdir -p "$work/bin/$v"
  for e in count_exact profile_workloads planning_once; do
    cp "$CARGO_TARGET_DIR/release/examples/$e" "$work/bin/$v/"
  done
done
# The examples read the planning fixtures relative to the bench crate.
cd "$root/crates/riskcore-bench"
for v in base variant; do echo "== $v: work counts"; "$work/bin/$v/count_exact"; done
for r in $(seq 1 "$rounds"); do
  for v in base variant; do
    echo "== round $r, $v"
    "$work/bin/$v/profile_workloads" 1
    "$work/bin/$v/planning_once" 5 1
  done
done
