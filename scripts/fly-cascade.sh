#!/usr/bin/env bash
# Flies a cascaded formation of depth 2 (1 leader, 2 followers, 4 followers of those) in real
# time by starting every process by hand, with flags only: no launcher, no scenario file. This is
# what a lab does on its computers. Stop it with Ctrl-C (or let it run for DURATION seconds): every
# process gets SIGTERM and leaves the bus clean.
#
#   scripts/fly-cascade.sh            # 40 s, swarm "cascade"
#   DURATION=120 SWARM=lab scripts/fly-cascade.sh
#   BIN=target/debug LOGS=/tmp/logs scripts/fly-cascade.sh   # other binaries, a log folder
#   (in another terminal)  target/release/echelon watch --swarm lab
set -euo pipefail
BIN=${BIN:-"$(cd "$(dirname "$0")/.." && pwd)/target/release"}
SWARM=${SWARM:-cascade}
DURATION=${DURATION:-40}
LOGS=${LOGS:-"$(mktemp -d /tmp/echelon-cascade.XXXXXX)"}
for b in mocap-emulator plant-proc leader-proc follower-proc echelon; do
  [ -x "$BIN/$b" ] || { echo "missing $BIN/$b: run 'cargo build --release --workspace' first" >&2; exit 1; }
done

pids=()
start() { # name binary args...
  local name=$1; shift
  "$@" --swarm "$SWARM" >"$LOGS/$name.log" 2>&1 &
  pids+=($!)
}
stop() {
  trap - EXIT INT TERM
  echo "stopping ${#pids[@]} processes"
  kill -TERM "${pids[@]}" 2>/dev/null || true
  wait "${pids[@]}" 2>/dev/null || true
  "$BIN/echelon" clean --swarm "$SWARM" || true
  echo "logs in $LOGS"
}
trap stop EXIT INT TERM

# The leader flies a circle of radius 3 m at 0.5 m/s, 1.5 m up; it starts when the six followers
# are at their initial references (the trigger (35)).
start mocap  "$BIN/mocap-emulator" --rate-hz 50
start p-lead "$BIN/plant-proc" --vehicle lead --position 3.5,0,0
start b-lead "$BIN/leader-proc" --vehicle lead \
  --path '{ kind = "circle", center_m = [0.0, 0.0, -1.5], radius_m = 3.0, speed_mps = 0.5 }' \
  --wait-for a,b,aa,ab,ba,bb
# Level 1: follow the leader 0.5 m behind, 1 m to either side.
start p-a "$BIN/plant-proc" --vehicle a --position 4.5,-0.5,0
start b-a "$BIN/follower-proc" --vehicle a --leader lead --offset 0.5,1.0,0 --estimator kalman
start p-b "$BIN/plant-proc" --vehicle b --position 2.5,-0.5,0
start b-b "$BIN/follower-proc" --vehicle b --leader lead --offset 0.5,-1.0,0 --estimator kalman
# Level 2: each follows a level-1 follower, 0.5 m behind, 0.5 m to either side.
start p-aa "$BIN/plant-proc" --vehicle aa --position 5.0,-1.0,0
start b-aa "$BIN/follower-proc" --vehicle aa --leader a --offset 0.5,0.5,0 --estimator kalman
start p-ab "$BIN/plant-proc" --vehicle ab --position 4.0,-1.0,0
start b-ab "$BIN/follower-proc" --vehicle ab --leader a --offset 0.5,-0.5,0 --estimator kalman
start p-ba "$BIN/plant-proc" --vehicle ba --position 3.0,-1.0,0
start b-ba "$BIN/follower-proc" --vehicle ba --leader b --offset 0.5,0.5,0 --estimator kalman
start p-bb "$BIN/plant-proc" --vehicle bb --position 2.0,-1.0,0
start b-bb "$BIN/follower-proc" --vehicle bb --leader b --offset 0.5,-0.5,0 --estimator kalman

echo "swarm $SWARM: ${#pids[@]} processes flying for $DURATION s (logs in $LOGS)"
for ((i = 0; i < DURATION; i += 10)); do
  sleep $((DURATION - i < 10 ? DURATION - i : 10))
  "$BIN/echelon" watch --swarm "$SWARM" --once | head -n 8
done
