// Small pieces the resource handlers share: permission checks, account field rules.
#pragma once

#include <string>

#include "app.hpp"
#include "cuffwatch/common/error.hpp"
#include "http/request_context.hpp"

namespace cuffwatch::server {

inline void require(const RequestContext& ctx, auth::Permission p) {
  if (!ctx.who().can(p)) throw common::forbidden("your role may not do this");
}

// 3..64 characters of [a-z0-9._-].
void check_username(const std::string& field, const std::string& username);
void check_password(const App& app, const std::string& field, const std::string& password);

}  // namespace cuffwatch::server
