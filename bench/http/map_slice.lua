-- wrk script: authenticated GET of map slices of one ready set (env CW_MAP_SET_ID), cycling through every AR node
-- and the 13 maps, in the format of env CW_FORMAT (f32 or png): what a browser viewer does when a clinician
-- scrubs through AR.
package.path = package.path .. ";" .. os.getenv("CW_BENCH_DIR") .. "/?.lua"
local report = require("report")
local maps = {"cuff", "supraspinatus", "infraspinatus", "subscapularis", "teres_minor", "Supraspinatus_A",
              "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I", "TeresMinor", "Subscapularis_S",
              "Subscapularis_M", "Subscapularis_I"}
local set_id = os.getenv("CW_MAP_SET_ID")
local format = os.getenv("CW_FORMAT") or "f32"
local n = 0
wrk.method = "GET"
wrk.headers["Authorization"] = "Bearer " .. os.getenv("CW_TOKEN")
function request()
  n = n + 1
  local ar = -90 + 4 * (n % 48)
  local map = maps[(math.floor(n / 48) % #maps) + 1]
  return wrk.format(nil, "/api/v1/map-sets/" .. set_id .. "/maps/" .. map .. "?ar=" .. ar .. "&format=" .. format)
end
function done(summary, latency, requests) report.done(summary, latency, requests, "GET /api/v1/map-sets/{id}/maps/{name}?format=" .. format) end
