#!/usr/bin/env bash
# The flight runtime's step time at another revision beside this tree's, in one run
# (issue 14: a refactor must leave the step within noise of before).
#   bash benchmarks/compare_revisions.sh REV [ROUNDS]
# Each round runs `bench_runtime.py --quick` (the synthetic paper-like bank, which each
# revision builds with its own code) at REV, then here; prints every round's medians.
set -euo pipefail
cd "$(dirname "$0")/.."
rev=${1:?usage: compare_revisions.sh REV [ROUNDS]}
rounds=${2:-3}
wt=$(mktemp -d)
trap 'git worktree remove --force "$wt" >/dev/null 2>&1 || true' EXIT
git worktree add --detach "$wt" "$rev" >/dev/null 2>&1
here=$(pwd)
median() { sed -n '/^mode  *step med/,/^LMPC step median/p' | grep -E '^(weights|models|moves) ' | awk '{printf "%s %s  ", $1, $2}'; }
echo "step medians (us), synthetic bank, --quick; REV = $rev ($(git rev-parse --short "$rev")), HEAD = $(git rev-parse --short HEAD)"
for r in $(seq "$rounds"); do
  old=$(cd "$wt" && PYTHONPATH="$wt" python benchmarks/bench_runtime.py --quick | median)
  new=$(cd "$here" && PYTHONPATH="$here" python benchmarks/bench_runtime.py --quick | median)
  echo "round $r  REV: $old  HEAD: $new"
done
