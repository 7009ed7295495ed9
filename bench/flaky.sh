#!/usr/bin/env bash
# Run the test suite N times in a row beside CPU hogs and count the runs that failed.
#
#   bash bench/flaky.sh [N] [PYTEST ARGS...]     e.g.  bash bench/flaky.sh 10
#                                                      bash bench/flaky.sh 2 tests/test_sim_clock.py
#
# Environment: HOGS (default 2) busy-looping processes beside the suite, which runs on
# VERIFLY_TEST_WORKERS (default 2) pytest-xdist workers as `bash run test` does; RUN_TIMEOUT
# (default 1200) wall seconds per run, after which the run is killed and counted failed;
# OUT (default runs/flaky-TIME) for one log per run. Every hog and run is bounded by a
# time-out and the hogs are ended on exit (also on Ctrl-C). Exit 0 only if every run
# passed. Not part of the tests: it is how "the suite passes under load" is measured.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"

runs="${1:-10}"
[ $# -gt 0 ] && shift
case "$runs" in
  '' | *[!0-9]* | 0) echo "flaky.sh: N must be a positive whole number, got '$runs'" >&2; exit 2 ;;
esac
hogs="${HOGS:-2}"
workers="${VERIFLY_TEST_WORKERS:-2}"  # as `bash run test` runs the suite
run_timeout="${RUN_TIMEOUT:-1200}"
out="${OUT:-runs/flaky-$(date -u +%Y%m%dT%H%M%SZ)}"
python="$here/.venv/bin/python"
[ -x "$python" ] || { echo "flaky.sh: no $python (run 'bash run test' once first)" >&2; exit 2; }
mkdir -p "$out"
# The environment `bash run test` gives the suite: the shared PRISM build on PATH, the
# airsim client's own venv where it is set up.
prism_bin="$here/../shared/tools/prism/bin"
if [ -x "$prism_bin/prism" ]; then
  export PATH="$(cd "$prism_bin" && pwd):$PATH"
fi
if [ -z "${VERIFLY_AIRSIM_PYTHON:-}" ] && [ -x "$here/.venv-airsim/bin/python" ]; then
  export VERIFLY_AIRSIM_PYTHON="$here/.venv-airsim/bin/python"
fi

hog_pids=()
stop_hogs() {
  for pid in "${hog_pids[@]}"; do
    kill "$pid" 2>/dev/null || true
  done
  for pid in "${hog_pids[@]}"; do
    wait "$pid" 2>/dev/null || true
  done
  hog_pids=()
}
trap stop_hogs EXIT
trap 'exit 130' INT TERM

budget=$(( runs * (run_timeout + 60) ))  # the hogs never outlive the longest possible session
for _ in $(seq 1 "$hogs"); do
  timeout "$budget" bash -c 'while :; do :; done' &
  hog_pids+=("$!")
done

failed=0
summary=()
for i in $(seq 1 "$runs"); do
  log="$out/run-$i.log"
  start=$(date +%s)
  set +e
  timeout --kill-after=30 "$run_timeout" "$python" -m pytest -n "$workers" -q -p no:cacheprovider "$@" >"$log" 2>&1
  code=$?
  set -e
  took=$(( $(date +%s) - start ))
  last="$(tail -n 1 "$log")"
  if [ "$code" -ne 0 ]; then
    failed=$(( failed + 1 ))
    [ "$code" -eq 124 ] && last="killed after ${run_timeout} s"
    grep -E '^(FAILED|ERROR) ' "$log" | sed "s/^/  run $i: /" || true
  fi
  summary+=("run $i: exit $code in ${took} s: $last")
  echo "run $i/$runs: exit $code in ${took} s: $last"
done
stop_hogs

{
  echo "flaky.sh: $runs runs on $workers workers beside $hogs CPU hogs, $failed failed (pytest args: ${*:-none})"
  printf '%s\n' "${summary[@]}"
} | tee "$out/summary.txt"
[ "$failed" -eq 0 ]
