#include "auth/principal.hpp"

namespace cuffwatch::server::auth {

bool is_role(std::string_view r) { return r == "admin" || r == "clinician" || r == "teleoperator" || r == "device"; }

std::uint32_t permissions_of(std::string_view role) {
  if (role == "admin")
    return kSelf | kUsersAdmin | kAuditRead | kPatientsRead | kPatientsWrite | kSessionsRead | kSessionsWrite | kSessionsRun |
           kCliniciansList | kMapsRead | kMapsBuild | kModelsRead | kModelsWrite;
  if (role == "clinician")
    return kSelf | kPatientsRead | kPatientsWrite | kSessionsRead | kSessionsWrite | kSessionsRun | kCliniciansList |
           kMapsRead | kMapsBuild | kModelsRead | kModelsWrite;
  if (role == "teleoperator")
    return kSelf | kPatientsRead | kSessionsRead | kSessionsRun | kCliniciansList | kMapsRead | kModelsRead;
  if (role == "device") return kSelf | kModelsRead;
  return 0;
}

store::Visibility Principal::visibility() const {
  using Scope = store::Visibility::Scope;
  if (user.role == "admin") return {Scope::all, user.id};
  if (user.role == "clinician") return {Scope::clinician, user.id};
  if (user.role == "teleoperator") return {Scope::teleoperator, user.id};
  return {Scope::none, user.id};
}

}  // namespace cuffwatch::server::auth
