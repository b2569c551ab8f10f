#!/usr/bin/env bash
# Runs the test binaries that start processes (server, worker and CLI processes killed, stopped,
# restarted and cancelled) many times in a row with the machine loaded, and reports every failure
# with its test name. A test that races its own processes fails here long before it fails in CI.
#
#   tests/stress.sh [RUNS]          RUNS rounds of every binary (default 30)
#
# Environment:
#   STRESS_LOAD     what runs beside the tests: `build` (default: release builds of sim-engine in a
#                   target directory of their own, one after another), `stress-ng` (two CPU
#                   workers; needs Debian's stress-ng) or `none`
#   STRESS_TESTS    the binaries, as `package:test` words (default below)
#   SEASIM_TEST_DATABASE_URL  enables the PostgreSQL tests, as in .ci/run; without it they skip
#   CARGO_TARGET_DIR          as in .ci/run (default /var/tmp/seasim-target)
#
# Prints a line per failed test and run, then per binary its runs, failures and the slowest run;
# exits 1 if anything failed. Logs of failed runs are kept under $STRESS_LOGS.
set -uo pipefail
cd "$(dirname "$0")/.."
RUNS="${1:-30}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/seasim-target}"
export CARGO_TERM_COLOR=never
export CARGO_INCREMENTAL=0
LOAD="${STRESS_LOAD:-build}"
TESTS="${STRESS_TESTS:-seasim-server:postgres seasim-server:margins seasim-server:restart seasim-server:jobs seasim:server}"
LOGS="${STRESS_LOGS:-$(mktemp -d /tmp/seasim-stress.XXXXXX)}"
mkdir -p "$LOGS"

args_of() { # package:test -> cargo test arguments
  echo "-p ${1%%:*} --test ${1##*:}"
}

echo "== building the test binaries"
for t in $TESTS; do
  # shellcheck disable=SC2046
  cargo test $(args_of "$t") --no-run -q || exit 2
done

load_pid=""
stop_load() {
  if [ -n "$load_pid" ]; then
    kill -- -"$load_pid" 2>/dev/null
    wait "$load_pid" 2>/dev/null
  fi
}
trap stop_load EXIT
case "$LOAD" in
  build)
    load_dir="${STRESS_LOAD_TARGET:-/var/tmp/seasim-stress-load}"
    set -m
    (while :; do
       rm -rf "$load_dir"
       cargo build -q --release -p sim-engine --target-dir "$load_dir" >/dev/null 2>&1
     done) &
    load_pid=$!
    set +m
    echo "== load: release builds of sim-engine beside the tests (pid $load_pid)" ;;
  stress-ng)
    command -v stress-ng >/dev/null || { echo "stress-ng is not installed (apt-get install stress-ng)"; exit 2; }
    set -m
    stress-ng --cpu 2 --quiet &
    load_pid=$!
    set +m
    echo "== load: stress-ng --cpu 2 (pid $load_pid)" ;;
  none) echo "== no load" ;;
  *) echo "STRESS_LOAD must be build, stress-ng or none, not '$LOAD'"; exit 2 ;;
esac

declare -A failures slowest
failed_total=0
for run in $(seq 1 "$RUNS"); do
  for t in $TESTS; do
    log="$LOGS/${t/:/-}-$run.log"
    start=$EPOCHREALTIME
    # shellcheck disable=SC2046
    cargo test -q $(args_of "$t") >"$log" 2>&1
    rc=$?
    took=$(awk -v a="$start" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }')
    if awk -v t="$took" -v s="${slowest[$t]:-0}" 'BEGIN { exit !(t > s) }'; then
      slowest[$t]=$took
    fi
    if [ "$rc" -ne 0 ]; then
      failures[$t]=$(( ${failures[$t]:-0} + 1 ))
      failed_total=$((failed_total + 1))
      # `cargo test -q` names a failed test as `NAME --- FAILED`, without -q as `test NAME ... FAILED`.
      names=$(sed -n -E 's/^(test )?([A-Za-z0-9_:]+) (---|\.\.\.) FAILED$/\2/p' "$log" | sort -u)
      [ -n "$names" ] || names="(no test named: exit $rc)"
      while read -r n; do echo "run $run/$RUNS: $t: FAILED $n (log $log)"; done <<< "$names"
    else
      rm -f "$log"
    fi
  done
  echo "run $run/$RUNS done, $failed_total failure(s) so far"
done

echo "== $RUNS runs of each binary, load: $LOAD"
for t in $TESTS; do
  printf '%-24s %3d runs  %3d failed  slowest %6.1f s\n' "$t" "$RUNS" "${failures[$t]:-0}" "${slowest[$t]}"
done
[ "$failed_total" -eq 0 ]
