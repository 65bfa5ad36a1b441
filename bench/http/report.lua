-- Shared by the wrk scripts: writes the run's figures as JSON to the file named by env CW_BENCH_OUT.
local M = {}
function M.done(summary, latency, requests, name)
  local out = os.getenv("CW_BENCH_OUT")
  local secs = summary.duration / 1e6
  local errors = summary.errors.connect + summary.errors.read + summary.errors.write + summary.errors.timeout + summary.errors.status
  local json = string.format(
    '{"benchmark": "%s", "requests": %d, "seconds": %.2f, "requests_per_second": %.1f, "errors": %d, ' ..
    '"non_2xx": %d, "latency_ms": {"mean": %.3f, "p50": %.3f, "p90": %.3f, "p99": %.3f, "max": %.3f}}\n',
    name, summary.requests, secs, summary.requests / secs, errors, summary.errors.status,
    latency.mean / 1000, latency:percentile(50) / 1000, latency:percentile(90) / 1000,
    latency:percentile(99) / 1000, latency.max / 1000)
  io.write(json)
  if out then
    local f = io.open(out, "w")
    f:write(json)
    f:close()
  end
end
return M
