#!/usr/bin/env bash
# Run a command N times in a row with K busy loops beside it (the "busy machine" test of
# issue 9 section 6); the loops are always killed, whatever happens (trap on EXIT/INT/TERM).
#
#   tools/under_load.sh [-n RUNS] [-k LOOPS] [--] COMMAND...
#   tools/under_load.sh -n 3 -k 4 -- python -m pytest tests/test_bridge_e2e.py -q
#
# Prints one line per run and a last line "passed P of N runs"; exits 0 only if all passed.
set -u
runs=3
loops=4
while [ $# -gt 0 ]; do
    case "$1" in
        -n) runs="$2"; shift 2 ;;
        -k) loops="$2"; shift 2 ;;
        --) shift; break ;;
        -h|--help) sed -n '2,8p' "$0"; exit 0 ;;
        *) break ;;
    esac
done
if [ $# -eq 0 ]; then
    echo "under_load.sh: error: no command given (see --help)" >&2
    exit 2
fi
case "$runs$loops" in
    *[!0-9]*) echo "under_load.sh: error: -n and -k take whole numbers" >&2; exit 2 ;;
esac

pids=()
cmd=""
stop_loops() {
    for pid in "${pids[@]}"; do
        kill "$pid" 2>/dev/null
    done
    for pid in "${pids[@]}"; do
        wait "$pid" 2>/dev/null
    done
    pids=()
}
interrupted() {
    # The command runs in the background (so this trap runs at once, not when it ends) and
    # there SIGINT is ignored: stop it by its pid.
    [ -n "$cmd" ] && kill "$cmd" 2>/dev/null
    stop_loops
    echo "under_load.sh: interrupted; busy loops stopped" >&2
    exit 130
}
trap stop_loops EXIT
trap interrupted INT TERM

for _ in $(seq 1 "$loops"); do
    (while :; do :; done) &
    pids+=("$!")
done
echo "under_load.sh: $loops busy loops (pids ${pids[*]}) beside $runs run(s) of: $*"

# Job control on: without it bash starts background commands with SIGINT ignored, and a Python
# started that way never raises KeyboardInterrupt, so every Ctrl-C test would fail here.
set -m
passed=0
for i in $(seq 1 "$runs"); do
    start=$(date +%s)
    "$@" &
    cmd=$!
    wait "$cmd"
    rc=$?
    cmd=""
    echo "under_load.sh: run $i/$runs exit $rc in $(( $(date +%s) - start )) s"
    [ "$rc" -eq 0 ] && passed=$((passed + 1))
done
echo "under_load.sh: passed $passed of $runs runs with $loops busy loops"
[ "$passed" -eq "$runs" ]
