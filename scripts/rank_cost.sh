#!/usr/bin/env bash
# The cost of a run on the ranks against one process (docs/parallel.md "Cost on the ranks,
# measured"): ROUNDS alternated rounds of the same short run as one process with 2 threads,
# `mpirun -np 1` with 2 threads, and `mpirun -np 2` with 1 thread per rank, printing per run
# the load average, µs per fluid particle-step (summary.json) and the steps.csv phase sums
# (each phase the slowest rank's time). `mpirun -np 1` runs twice: with Open MPI's default
# binding (one core per rank when it starts at most two, so the 2 threads share one core)
# and with `--bind-to none`.
#
#   scripts/rank_cost.sh 3d [ROUNDS] [EXTRA MPIRUN OPTIONS...]
#   scripts/rank_cost.sh 2d [ROUNDS] [EXTRA MPIRUN OPTIONS...]
#
# MPH (default target/release/mph, built with --features mpi) is the binary measured;
# MPH_BEFORE, if set, is another build measured on 2 ranks in the same rounds (a before/after
# comparison in one session).
# Why alternated rounds: the machine is shared, and a load that changes between two
# configurations would otherwise be read as a difference between them.
set -euo pipefail
case_name=${1:?3d or 2d}
rounds=${2:-3}
shift $(( $# >= 2 ? 2 : $# ))
extra=("$@")
mph=${MPH:-target/release/mph}
case "$case_name" in
  3d) args=(cases/dam_break_3d.toml --set end_time=0.01) ;;
  2d) args=(cases/dam_break_2d.toml --set spacing=5e-4 --set time_step=5e-4 --set end_time=0.02) ;;
  *) echo "unknown case $case_name (3d or 2d)" >&2; exit 2 ;;
esac
args+=(--set output_interval=0 --quiet)
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
run_one() { # label, command...
  local label=$1; shift
  local dir="$out/$label"
  rm -rf "$dir"
  local load; load=$(cut -d' ' -f1 /proc/loadavg)
  "$@" --out "$dir" >/dev/null
  python3 - "$dir" "$label" "$load" <<'PY'
import csv, json, sys
d, label, load = sys.argv[1:]
s = json.load(open(f"{d}/summary.json"))
rows = list(csv.DictReader(open(f"{d}/steps.csv")))
phases = ["neighbor_seconds", "assembly_seconds", "setup_seconds",
          "solve_seconds", "step_seconds"]
sums = {p: sum(float(r[p]) for r in rows if p in r) for p in phases if p in rows[0]}
its = sum(int(r["iterations"]) for r in rows)
print(f"{label:>15}  load {load:>5}  {s['microseconds_per_fluid_particle_step']:8.1f} us  "
      f"its {its}  " + "  ".join(f"{p.replace('_seconds','')} {v:.2f}" for p, v in sums.items()),
      flush=True)
PY
}
for round in $(seq 1 "$rounds"); do
  echo "== round $round"
  run_one one_process_2t "$mph" --threads 2 run "${args[@]}"
  run_one np1_2t mpirun --oversubscribe "${extra[@]}" -np 1 "$mph" --threads 2 run "${args[@]}"
  run_one np1_2t_unbound mpirun --oversubscribe --bind-to none "${extra[@]}" -np 1 "$mph" \
    --threads 2 run "${args[@]}"
  if [[ -n ${MPH_BEFORE:-} ]]; then
    run_one np2_1t_before mpirun --oversubscribe "${extra[@]}" -np 2 "$MPH_BEFORE" --threads 1 \
      run "${args[@]}"
  fi
  run_one np2_1t mpirun --oversubscribe "${extra[@]}" -np 2 "$mph" --threads 1 run "${args[@]}"
done
