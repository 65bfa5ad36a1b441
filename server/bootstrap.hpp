// First start on an empty database: the admin account (password from CUFFWATCH_ADMIN_PASSWORD, or
// generated into DATA_DIR/initial-admin-password, mode 0600) and, unless disabled, a demo clinic.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "cuffwatch/common/config.hpp"
#include "cuffwatch/store/database.hpp"

namespace cuffwatch::server {

struct BootstrapResult {
  bool created_admin = false;
  std::optional<std::filesystem::path> admin_password_file;   // when the password was generated
  std::optional<std::filesystem::path> demo_password_file;
};

// Does nothing when any account exists. Throws common::Error when the bootstrap password is unusable.
BootstrapResult bootstrap(store::Connection& conn, const common::Config& config, const std::filesystem::path& data_dir,
                          const std::optional<std::string>& admin_password);

}  // namespace cuffwatch::server
