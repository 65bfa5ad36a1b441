#!/usr/bin/env bash
# HTTP load benchmarks (wrk, loopback only, bounded in time): starts a server on a temp data dir, seeds
# 10,000 patients, then runs GET /api/v1/patients?limit=50 and POST /api/v1/patients with 64 connections, then map
# slices (f32 and PNG) of the default passive map set with 16 connections.
# Results: bench/results/http_*.json. Usage: bench/http/run.sh [SECONDS] (default 30).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
build="${CW_BUILD_DIR:-$root/build}"
secs="${1:-30}"
data="$(mktemp -d /tmp/cuffwatch-bench-XXXXXX)"
out="$data/server.out"
export CUFFWATCH_ADMIN_PASSWORD="bench-admin-password"
# Request logging stays on (as in production); its cost is part of the figure.
"$build/server/cuffwatch" --host 127.0.0.1 --port 0 --data-dir "$data" --no-demo >"$out" 2>"$data/server.err" &
pid=$!
trap 'kill -TERM $pid 2>/dev/null; wait $pid 2>/dev/null; rm -rf "$data"' EXIT
for _ in $(seq 100); do grep -q '^listening on ' "$out" 2>/dev/null && break; sleep 0.1; done
base="$(sed -n 's/^listening on //p' "$out")"
"$build/tools/cuffwatch-seed" "$data/cuffwatch.sqlite3" --patients 10000
token="$(curl -sS -X POST "$base/api/v1/auth/login" -H 'Content-Type: application/json' \
  -d "{\"username\":\"admin\",\"password\":\"$CUFFWATCH_ADMIN_PASSWORD\"}" | sed -n 's/.*"token":"\([^"]*\)".*/\1/p')"
mkdir -p "$root/bench/results"
export CW_TOKEN="$token" CW_BENCH_DIR="$here" CW_RUN_ID="$$"
CW_BENCH_OUT="$root/bench/results/http_patients_list.json" \
  wrk -t2 -c64 -d"${secs}s" --latency -s "$here/patients_list.lua" "$base/api/v1/patients?limit=50"
CW_BENCH_OUT="$root/bench/results/http_patients_create.json" \
  wrk -t2 -c64 -d"${secs}s" --latency -s "$here/patients_create.lua" "$base/api/v1/patients"
echo "patients now: $(sqlite3 "$data/cuffwatch.sqlite3" 'SELECT COUNT(*) FROM patients')"

# Map slices: the default passive set (built here, ~5 s), then slices in both forms across every AR and map.
set_id="$(curl -sS -X POST "$base/api/v1/map-sets" -H "Authorization: Bearer $token" -H 'Content-Type: application/json' -d '{}' \
  | sed -n 's/.*"id":\([0-9]*\),"kind".*/\1/p')"
curl -sS -o /dev/null "$base/api/v1/map-sets/$set_id?wait=60" -H "Authorization: Bearer $token"
for format in f32 png; do
  CW_MAP_SET_ID="$set_id" CW_FORMAT="$format" CW_BENCH_OUT="$root/bench/results/http_map_slice_$format.json" \
    wrk -t2 -c16 -d"${secs}s" --latency -s "$here/map_slice.lua" "$base"
done
