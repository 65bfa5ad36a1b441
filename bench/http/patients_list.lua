-- wrk script: authenticated GET /api/v1/patients?limit=50 (token from env CW_TOKEN).
package.path = package.path .. ";" .. os.getenv("CW_BENCH_DIR") .. "/?.lua"
local report = require("report")
wrk.method = "GET"
wrk.headers["Authorization"] = "Bearer " .. os.getenv("CW_TOKEN")
function done(summary, latency, requests) report.done(summary, latency, requests, "GET /api/v1/patients?limit=50") end
