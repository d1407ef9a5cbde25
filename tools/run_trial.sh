#!/usr/bin/env bash
# Run one simulated walking trial (normally via `make run`):
#   walker-sim and walker-analysis (live gait analysis) in the background, walker-monitor in
#   the foreground (terminal view; a live plot window when a display is available; the figure
#   is saved as PNG at the end); when the monitor ends, the nodes are stopped with SIGINT.
#   Exit status: the monitor's.
#
# Environment (defaults):
#   WALKER_DURATION=30          seconds of walking (sim `duration`, monitor `duration`; passed as double)
#   WALKER_PARAMS=table5_1      parameter set of the simulator (sim `params`)
#   WALKER_MODEL=hunt_crossley  contact model: hunt_crossley | impact (sim `model`)
#   ROS_DOMAIN_ID=17            ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (both only if unset)
#   WALKER_PNG=walker_monitor.png   where the monitor saves its figure at the end
#   WALKER_PLOT=auto            live plot window: auto (when DISPLAY is set), true, false
#   WALKER_SIM_CMD="walker-sim"  WALKER_MONITOR_CMD="walker-monitor"   commands to run
#   WALKER_ANALYSIS_CMD="walker-analysis"
#     (e.g. WALKER_SIM_CMD="ros2 run walker_sim sim" in a colcon workspace)
#   WALKER_SIM_ARGS, WALKER_MONITOR_ARGS  extra --ros-args arguments, e.g. "-p rate:=200.0"
#   WALKER_STOP_TIMEOUT=10      seconds to wait for the simulator after SIGINT
#   WALKER_BAG=trials/sim_<params>_<YYYYmmdd-HHMMSS>   the trial is recorded there (walker-record, mcap);
#                               WALKER_BAG=none: not recorded. Post-process it with walker-postprocess.
#   WALKER_RECORD_CMD="walker-record"
#   WALKER_FOXGLOVE=0           1: also run the Foxglove view (walker-foxglove) and print its address
#   WALKER_FOXGLOVE_HOST=127.0.0.1  WALKER_FOXGLOVE_PORT=8765   where it listens (another host: ask for it here)
#   WALKER_FOXGLOVE_CMD="walker-foxglove"
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ENV_FILE="${WALKER_VENV:-$ROOT/.venv}/walker_env.sh"
if [[ -f "$ENV_FILE" ]]; then
  set +u
  # shellcheck source=/dev/null
  . "$ENV_FILE"
  set -u
elif [[ -z "${AMENT_PREFIX_PATH:-}" ]]; then
  echo "run_trial.sh: $ENV_FILE missing: run 'make setup' (or source a ROS 2 workspace)" >&2
  exit 1
fi

export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-17}"

DURATION="${WALKER_DURATION:-30}"
PARAMS="${WALKER_PARAMS:-table5_1}"
MODEL="${WALKER_MODEL:-hunt_crossley}"
STOP_TIMEOUT="${WALKER_STOP_TIMEOUT:-10}"
read -r -a SIM_CMD <<<"${WALKER_SIM_CMD:-walker-sim}"
read -r -a MONITOR_CMD <<<"${WALKER_MONITOR_CMD:-walker-monitor}"
read -r -a ANALYSIS_CMD <<<"${WALKER_ANALYSIS_CMD:-walker-analysis}"
read -r -a RECORD_CMD <<<"${WALKER_RECORD_CMD:-walker-record}"
read -r -a FOXGLOVE_CMD <<<"${WALKER_FOXGLOVE_CMD:-walker-foxglove}"
case "${WALKER_FOXGLOVE:-0}" in
  1|true) FOXGLOVE=1 ;;
  0|false|"") FOXGLOVE=0 ;;
  *) echo "run_trial.sh: WALKER_FOXGLOVE must be 0 or 1" >&2; exit 2 ;;
esac
FOXGLOVE_HOST="${WALKER_FOXGLOVE_HOST:-127.0.0.1}"
FOXGLOVE_PORT="${WALKER_FOXGLOVE_PORT:-8765}"
if ! [[ "$FOXGLOVE_PORT" =~ ^[0-9]+$ ]] || (( FOXGLOVE_PORT > 65535 )); then
  echo "run_trial.sh: WALKER_FOXGLOVE_PORT must be a port number, got '$FOXGLOVE_PORT'" >&2
  exit 2
fi
BAG="${WALKER_BAG:-trials/sim_${PARAMS//[^A-Za-z0-9_]/_}_$(date +%Y%m%d-%H%M%S)}"
if [[ "$BAG" == none ]]; then BAG=""; fi
if [[ -n "$BAG" && -e "$BAG" ]]; then
  echo "run_trial.sh: WALKER_BAG=$BAG exists: give a new path (or WALKER_BAG=none)" >&2
  exit 2
fi
PNG="${WALKER_PNG:-walker_monitor.png}"
case "${WALKER_PLOT:-auto}" in
  auto) if [[ -n "${DISPLAY:-}" ]]; then PLOT=true; else PLOT=false; fi ;;
  true|false) PLOT="$WALKER_PLOT" ;;
  *) echo "run_trial.sh: WALKER_PLOT must be auto, true or false" >&2; exit 2 ;;
esac
read -r -a SIM_EXTRA <<<"${WALKER_SIM_ARGS:-}"
read -r -a MONITOR_EXTRA <<<"${WALKER_MONITOR_ARGS:-}"

# `duration` is a double parameter: an integer literal would be rejected by rclpy.
if [[ "$DURATION" =~ ^[0-9]+$ ]]; then
  DURATION="$DURATION.0"
elif [[ "$DURATION" =~ ^[0-9]+\.$ ]]; then
  DURATION="${DURATION}0"
elif ! [[ "$DURATION" =~ ^[0-9]*\.[0-9]+$ ]]; then
  echo "run_trial.sh: WALKER_DURATION must be a number of seconds, got '$DURATION'" >&2
  exit 2
fi

echo "[run_trial] ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE" \
     "params=$PARAMS model=$MODEL duration=${DURATION}s bag=${BAG:-none}" >&2

# subscribers the trial waits for: analysis + monitor (+ recorder) (+ Foxglove view)
WAIT_FOR=$(( 2 + FOXGLOVE ))
if [[ -n "$BAG" ]]; then WAIT_FOR=$(( WAIT_FOR + 1 )); fi
FOXGLOVE_PID=""
if (( FOXGLOVE )); then
  (
    trap - INT
    exec "${FOXGLOVE_CMD[@]}" --ros-args -p host:="$FOXGLOVE_HOST" -p port:="$FOXGLOVE_PORT" -p params:="$PARAMS"
  ) &
  FOXGLOVE_PID=$!
  url_host="$FOXGLOVE_HOST"; [[ "$url_host" == *:* ]] && url_host="[$url_host]"
  echo "[run_trial] Foxglove: ws://$url_host:$FOXGLOVE_PORT  (Foxglove app: Open connection -> Foxglove WebSocket;" \
       "layout: $ROOT/walker_analysis/foxglove/walker_layout.json)" >&2
fi

# Background jobs of a non-interactive shell ignore SIGINT; `trap - INT` in the
# subshell restores the default so that the simulator can be stopped with SIGINT.
(
  trap - INT
  # the trial starts once the analysis node, the monitor (and the recorder) have subscribed: all of them
  # see it from its first sample
  exec "${SIM_CMD[@]}" --ros-args -p params:="$PARAMS" -p model:="$MODEL" -p duration:="$DURATION" \
    -p wait_for_subscribers:="$WAIT_FOR" \
    ${SIM_EXTRA[@]+"${SIM_EXTRA[@]}"}
) &
SIM_PID=$!
(
  trap - INT
  exec "${ANALYSIS_CMD[@]}" --ros-args -p params:="$PARAMS"
) &
ANALYSIS_PID=$!
RECORD_PID=""
if [[ -n "$BAG" ]]; then
  mkdir -p "$(dirname "$BAG")"
  (
    trap - INT
    exec "${RECORD_CMD[@]}" --ros-args -p output:="$BAG" -p params:="$PARAMS"
  ) &
  RECORD_PID=$!
fi

stop_sim() {
  local rc=0 waited=0
  if kill -0 "$SIM_PID" 2>/dev/null; then
    kill -INT "$SIM_PID" 2>/dev/null || true
    while kill -0 "$SIM_PID" 2>/dev/null && (( waited < STOP_TIMEOUT * 10 )); do
      sleep 0.1
      waited=$((waited + 1))
    done
    if kill -0 "$SIM_PID" 2>/dev/null; then
      echo "[run_trial] simulator did not stop ${STOP_TIMEOUT}s after SIGINT: killing it" >&2
      kill -KILL "$SIM_PID" 2>/dev/null || true
    fi
  fi
  wait "$SIM_PID" 2>/dev/null || rc=$?
  SIM_PID=""
  return "$rc"
}
stop_analysis() {
  if [[ -n "${ANALYSIS_PID:-}" ]] && kill -0 "$ANALYSIS_PID" 2>/dev/null; then
    kill -INT "$ANALYSIS_PID" 2>/dev/null || true
    for _ in $(seq 1 $((STOP_TIMEOUT * 10))); do kill -0 "$ANALYSIS_PID" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$ANALYSIS_PID" 2>/dev/null || true
  fi
  wait "$ANALYSIS_PID" 2>/dev/null || true
  ANALYSIS_PID=""
}
stop_recorder() {   # SIGINT closes the bag cleanly; returns the recorder's exit status
  local rc=0
  [[ -n "${RECORD_PID:-}" ]] || return 0
  if kill -0 "$RECORD_PID" 2>/dev/null; then
    kill -INT "$RECORD_PID" 2>/dev/null || true
    for _ in $(seq 1 $((STOP_TIMEOUT * 10))); do kill -0 "$RECORD_PID" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$RECORD_PID" 2>/dev/null || true
  fi
  wait "$RECORD_PID" 2>/dev/null || rc=$?
  RECORD_PID=""
  return "$rc"
}
stop_foxglove() {
  if [[ -n "${FOXGLOVE_PID:-}" ]] && kill -0 "$FOXGLOVE_PID" 2>/dev/null; then
    kill -INT "$FOXGLOVE_PID" 2>/dev/null || true
    for _ in $(seq 1 $((STOP_TIMEOUT * 10))); do kill -0 "$FOXGLOVE_PID" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$FOXGLOVE_PID" 2>/dev/null || true
  fi
  [[ -z "${FOXGLOVE_PID:-}" ]] || wait "$FOXGLOVE_PID" 2>/dev/null || true
  FOXGLOVE_PID=""
}
cleanup() { stop_foxglove; stop_analysis; [[ -n "${SIM_PID:-}" ]] && stop_sim || true; stop_recorder || true; }
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

set +e
"${MONITOR_CMD[@]}" --ros-args -p duration:="$DURATION" -p plot:="$PLOT" -p save_png_at_end:=true \
  -p png_path:="$PNG" ${MONITOR_EXTRA[@]+"${MONITOR_EXTRA[@]}"}
MONITOR_RC=$?
stop_analysis
stop_sim
SIM_RC=$?
sleep 0.5          # the last messages reach the recorder
stop_recorder
RECORD_RC=$?
stop_foxglove
set -e

echo "[run_trial] monitor exit status $MONITOR_RC, simulator exit status $SIM_RC" >&2
if [[ -n "$BAG" ]]; then
  if (( RECORD_RC == 0 )) && [[ -f "$BAG/metadata.yaml" ]]; then
    echo "trial recorded: $BAG  (inspect: walker-bag info $BAG; post-process: walker-postprocess process $BAG --out ${BAG}_pp)"
  else
    echo "[run_trial] recorder exit status $RECORD_RC: the bag $BAG may need 'walker-bag repair'" >&2
  fi
fi
exit "$MONITOR_RC"
