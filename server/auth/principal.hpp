// Roles, what each may do, and the principal a request acts as: a user seen through a token whose
// role scope can only narrow, never widen, what the user may do.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "cuffwatch/store/records.hpp"

namespace cuffwatch::server::auth {

enum Permission : std::uint32_t {
  kSelf = 1u << 0,            // own account: me, password, logout, own service tokens
  kUsersAdmin = 1u << 1,      // manage accounts, other users' service tokens
  kAuditRead = 1u << 2,
  kPatientsRead = 1u << 3,
  kPatientsWrite = 1u << 4,
  kSessionsRead = 1u << 5,
  kSessionsWrite = 1u << 6,   // create and edit session records
  kSessionsRun = 1u << 7,     // start, finish, abort
  kCliniciansList = 1u << 8,
  kMapsRead = 1u << 9,        // strain-map sets and their slices (not personal data; a patient's view checks access)
  kMapsBuild = 1u << 10,      // request and cancel map-set builds
  kModelsRead = 1u << 11,     // list and read musculoskeletal models (no personal data)
  kModelsWrite = 1u << 12,    // upload models
};

bool is_role(std::string_view role);
std::uint32_t permissions_of(std::string_view role);

struct Principal {
  store::UserRecord user;
  store::Id token_id = 0;
  std::string token_kind;          // session | service
  std::string token_role;          // the scope
  std::optional<std::string> token_expires_at;
  std::uint32_t permissions = 0;   // permissions_of(user.role) & permissions_of(token_role)

  bool can(Permission p) const { return (permissions & p) != 0; }
  // Which patients and sessions this principal sees (decided by the user's role).
  store::Visibility visibility() const;
};

}  // namespace cuffwatch::server::auth
