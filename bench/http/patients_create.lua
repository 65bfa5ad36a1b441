-- wrk script: authenticated POST /api/v1/patients, a unique pseudonym per request.
package.path = package.path .. ";" .. os.getenv("CW_BENCH_DIR") .. "/?.lua"
local report = require("report")
local counter = 0

local threads = {}
function setup(thread)
  thread:set("thread_id", #threads + 1)
  table.insert(threads, thread)
end
local token = os.getenv("CW_TOKEN")
local run = os.getenv("CW_RUN_ID") or "0"
function request()
  counter = counter + 1
  local body = string.format(
    '{"pseudonym":"W%s-%d-%d","name":"Load Test %d","date_of_birth":"1970-05-01","sex":"unknown","affected_side":"right"}',
    run, thread_id, counter, counter)
  return wrk.format("POST", nil, {["Authorization"] = "Bearer " .. token, ["Content-Type"] = "application/json"}, body)
end
function done(summary, latency, requests) report.done(summary, latency, requests, "POST /api/v1/patients") end
