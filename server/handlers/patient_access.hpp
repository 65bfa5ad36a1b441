// The one place that decides whether the caller may see a patient (404 when it does not exist,
// 403 when it is not theirs); sessions use it too.
#pragma once

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"
#include "http/request_context.hpp"

namespace cuffwatch::server {

store::PatientRecord visible_patient(store::Connection& conn, const RequestContext& ctx, store::Id id);

}  // namespace cuffwatch::server
