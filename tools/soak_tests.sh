#!/usr/bin/env bash
# N consecutive full runs of the README's test command in a fresh clone of HEAD, with
# one core kept busy (issue 10: a suite that never flakes on a busy 2-core machine).
# Usage: tools/soak_tests.sh [N=20] [LOG_DIR=soak-logs] [PYTEST_ARGS...]; stops at the
# first failure. PYTEST_ARGS (e.g. test files) soak a part of the suite instead.
set -u
n=${1:-20}
logs=$(realpath -m "${2:-soak-logs}")
shift $(( $# < 2 ? $# : 2 ))
repo=$(git rev-parse --show-toplevel)
clone=$(mktemp -d)/harmonic-gait
git clone -q "$repo" "$clone"
mkdir -p "$logs"
cd "$clone" || exit 1
export PYTHONPATH="$clone/src" MUJOCO_GL=egl
python -c "while True: pass" &
busy=$!
trap 'kill $busy' EXIT
echo "soak of $(git log --oneline -1) in $clone, logs in $logs"
for i in $(seq 1 "$n"); do
  start=$(date +%s)
  if [ $# -gt 0 ]; then
    python -m pytest -q -p no:cacheprovider "$@" > "$logs/run_$i.log" 2>&1
  else
    python -m pytest -n 2 --dist loadgroup -m "not serial" -q -p no:cacheprovider > "$logs/run_$i.log" 2>&1 \
      && python -m pytest -m serial -q -p no:cacheprovider >> "$logs/run_$i.log" 2>&1
  fi
  rc=$?
  echo "run $i rc=$rc wall=$(( $(date +%s) - start ))s $(tail -1 "$logs/run_$i.log")" | tee -a "$logs/summary.log"
  [ "$rc" -ne 0 ] && exit "$rc"
done
