// Typed errors thrown at the core's boundary: a machine-readable code, a message for people and,
// when one input is at fault, the field that names it. The server maps each kind to an HTTP status.
#pragma once

#include <stdexcept>
#include <string>

namespace cuffwatch::common {

enum class ErrorKind {
  invalid_input,   // the caller sent something wrong (400)
  unauthorized,    // no or bad credentials (401)
  forbidden,       // authenticated, but not allowed (403)
  not_found,       // no such resource (404)
  conflict,        // clashes with the current state (409)
  too_large,       // over a size limit (413)
  unsupported_media_type,  // a body in a format the endpoint does not take (415)
  unavailable,     // temporarily cannot serve (503)
  internal,        // a bug or an unexpected failure (500)
};

class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, std::string code, const std::string& message, std::string field = {})
      : std::runtime_error(message), kind_(kind), code_(std::move(code)), field_(std::move(field)) {}

  ErrorKind kind() const noexcept { return kind_; }
  const std::string& code() const noexcept { return code_; }
  const std::string& field() const noexcept { return field_; }

 private:
  ErrorKind kind_;
  std::string code_;
  std::string field_;
};

inline Error invalid_field(std::string field, const std::string& message) {
  return Error(ErrorKind::invalid_input, "invalid_field", message, std::move(field));
}
inline Error missing_field(std::string field) {
  return Error(ErrorKind::invalid_input, "missing_field", "'" + field + "' is required", field);
}
inline Error not_found(const std::string& what) {
  return Error(ErrorKind::not_found, "not_found", what + " not found");
}
inline Error conflict(const std::string& message, std::string field = {}) {
  return Error(ErrorKind::conflict, "conflict", message, std::move(field));
}
inline Error forbidden(const std::string& message) {
  return Error(ErrorKind::forbidden, "forbidden", message);
}

}  // namespace cuffwatch::common
