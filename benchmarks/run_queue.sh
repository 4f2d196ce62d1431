#!/usr/bin/env bash
# Runs the learning runs of a queue file one after another, each bounded by a wall-clock
# limit and resumable (resume=auto), so two of these side by side keep both cores busy and
# a session that ends mid-run loses only the cycles since the last checkpoint.
#
#   benchmarks/run_queue.sh QUEUE_FILE
#
# Each non-comment line of QUEUE_FILE is "<timeout_s> <log name> <recipes/train.py args...>".
# The first such line is taken out under a lock (QUEUE_FILE.lock, so several runners can
# share one queue and the file can be edited between jobs), run with
# `timeout -s TERM <timeout_s> python recipes/train.py <args> progress=false resume=auto`,
# its output appended to <log name>.log in $RUN_QUEUE_LOGS (default benchmarks/runs/logs),
# and its start and end (with the exit status: 124 when the limit stopped it) logged in
# QUEUE_FILE.done. A line whose arguments start with a script of the repository
# ("<timeout_s> <log name> recipes/retest.py RUN_DIR --rollouts 100") runs that script with
# its own arguments instead, so a run's retest can follow it in the queue. The runner stops
# when the queue holds no job. $PYTHON picks the interpreter (default: the repository's .venv).
set -uo pipefail
queue=$(realpath "$1")
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
python=${PYTHON:-$root/.venv/bin/python}
logs=$(realpath -m "${RUN_QUEUE_LOGS:-$root/benchmarks/runs/logs}")
mkdir -p "$logs"
while true; do
  job=$(
    flock "$queue.lock" bash -c '
      line=$(grep -v -e "^[[:space:]]*#" -e "^[[:space:]]*$" "$1" | head -n 1)
      if [ -n "$line" ]; then
        grep -v -x -F -e "$line" "$1" > "$1.tmp"; mv "$1.tmp" "$1"
      fi
      printf "%s" "$line"' _ "$queue"
  )
  [ -z "$job" ] && break
  read -r limit log args <<< "$job"
  echo "$(date -Is) start $job" >> "$queue.done"
  if [[ "${args%% *}" == *.py ]]; then
    command=($args)
  else
    command=(recipes/train.py $args progress=false resume=auto)
  fi
  # this checkout's package and recipes first: a queue run from a git worktree with another
  # checkout's editable venv ($PYTHON) must run the worktree's code, not the venv's
  (cd "$root" && PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" timeout -s TERM "$limit" "$python" "${command[@]}" \
    >> "$logs/$log.log" 2>&1)
  rc=$?
  echo "$(date -Is) end rc=$rc $log" >> "$queue.done"
done
