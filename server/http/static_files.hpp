// Serving the browser UI from web/: known MIME types only, no path traversal (decoded ".." segments,
// backslashes and anything resolving outside the root are refused), ETag revalidation.
#pragma once

#include <filesystem>
#include <optional>

#include "http/types.hpp"

namespace cuffwatch::server {

class StaticFiles {
 public:
  explicit StaticFiles(std::filesystem::path root);
  // nullopt: not a static path (the caller answers 404); otherwise the response (200, 304, 400, 404).
  Response serve(const Request& req, const std::string& decoded_path) const;
  const std::filesystem::path& root() const { return root_; }

 private:
  std::filesystem::path root_;
};

}  // namespace cuffwatch::server
