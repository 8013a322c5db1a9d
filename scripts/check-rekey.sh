#!/bin/bash
# Checks a rekeying of stored databases (key scheme 1 -> 2, `store::rekey`) against the
# originals: each database given is copied into OUT, opened (so rekeyed) by the savo-sweep
# binary BIN, and every row of every table that names a job compared with the original's,
# old keys mapped through job_key_renames. One line per database: jobs, jobs rekeyed, rows
# that differ either way (0 when nothing but the keys moved), the key scheme and schema after.
#
#   scripts/check-rekey.sh BIN OUT results/*.sqlite
set -eu
BIN=$1; OUT=$2; shift 2; mkdir -p "$OUT"
for f in "$@"; do
  n=$(basename "$f" .sqlite)
  cp "$f" "$OUT/$n.sqlite"; "$BIN" status --db "$OUT/$n.sqlite" > /dev/null 2>&1 || true  # exits 1 where jobs failed
  q() { sqlite3 "$OUT/$n.sqlite" "ATTACH '$f' AS o; $1"; }
  m="COALESCE((SELECT job_key FROM job_key_renames r WHERE r.old_key = x.job_key), x.job_key)"
  diff=0
  for spec in "evals:step, return_mean, return_std, wall_seconds" "eval_metrics:step, name, value" "q_probes:step, critic, grid, dims, baseline, obs, q_values, proposals" "attempts:attempt, worker, started_at, finished_at, outcome, resumed_from" "sweep_jobs:sweep" "jobs:sweep, method, env, seed, config, status, error, created_at, started_at, finished_at, wall_seconds, env_steps, steps_per_second, param_count, peak_rss_mb, peak_job_mb, device, git_commit, worker, heartbeat_at, attempts"; do
    t=${spec%%:*}; c=${spec#*:}
    a=$(q "SELECT COUNT(*) FROM (SELECT $m, $c FROM o.$t x EXCEPT SELECT job_key, $c FROM main.$t)")
    b=$(q "SELECT COUNT(*) FROM (SELECT job_key, $c FROM main.$t EXCEPT SELECT $m, $c FROM o.$t x)")
    diff=$((diff + a + b))
  done
  echo "$n: jobs $(q 'SELECT COUNT(*) FROM main.jobs'), rekeyed $(q 'SELECT COUNT(*) FROM job_key_renames'), rows differing $diff, scheme $(q "SELECT value FROM meta WHERE key='job_key_scheme'"), schema $(q "SELECT value FROM meta WHERE key='schema_version'")"
done
