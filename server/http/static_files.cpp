#include "http/static_files.hpp"

#include <fstream>
#include <sstream>

#include "http/responses.hpp"

namespace cuffwatch::server {
namespace fs = std::filesystem;

namespace {

const char* mime_type(const std::string& ext) {
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js" || ext == ".mjs") return "text/javascript; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".json") return "application/json; charset=utf-8";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".png") return "image/png";
  if (ext == ".ico") return "image/x-icon";
  if (ext == ".woff2") return "font/woff2";
  if (ext == ".txt") return "text/plain; charset=utf-8";
  return nullptr;
}

}  // namespace

StaticFiles::StaticFiles(fs::path root) : root_(fs::weakly_canonical(root)) {}

Response StaticFiles::serve(const Request& req, const std::string& decoded) const {
  const unsigned v = req.version();
  auto not_found = [&] { return error_response(http::status::not_found, "not_found", "no such page", {}, v); };
  // Refuse anything that could step outside the root, however it was spelt.
  if (decoded.find('\\') != std::string::npos || decoded.find("/.") != std::string::npos)
    return error_response(http::status::bad_request, "invalid_path", "the path is not allowed", {}, v);
  std::string rel = decoded == "/" ? "index.html" : decoded.substr(1);
  fs::path file = root_ / rel;
  std::error_code ec;
  fs::path real = fs::weakly_canonical(file, ec);
  if (ec) return not_found();
  auto [end, _] = std::mismatch(root_.begin(), root_.end(), real.begin(), real.end());
  if (end != root_.end()) return error_response(http::status::bad_request, "invalid_path", "the path is not allowed", {}, v);
  if (!fs::is_regular_file(real, ec)) return not_found();
  const char* type = mime_type(real.extension().string());
  if (!type) return not_found();

  const auto size = fs::file_size(real, ec);
  const auto mtime = fs::last_write_time(real, ec).time_since_epoch().count();
  std::ostringstream etag;
  etag << '"' << std::hex << size << '-' << mtime << '"';
  Response r;
  r.version(v);
  r.set(http::field::etag, etag.str());
  // Revalidate every time: the UI is small and must never run a stale module against a newer API.
  r.set(http::field::cache_control, "no-cache");
  if (req[http::field::if_none_match] == etag.str()) {
    r.result(http::status::not_modified);
    return r;
  }
  std::ifstream in(real, std::ios::binary);
  if (!in) return not_found();
  std::ostringstream body;
  body << in.rdbuf();
  r.result(http::status::ok);
  r.set(http::field::content_type, type);
  r.body() = body.str();
  if (req.method() == http::verb::head) {
    r.content_length(r.body().size());
    r.body().clear();
    return r;
  }
  r.prepare_payload();
  return r;
}

}  // namespace cuffwatch::server
