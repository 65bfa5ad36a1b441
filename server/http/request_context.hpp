// What a handler gets: the request, its decoded path and query, path parameters, and the principal
// it acts as (after authentication), plus helpers to read query parameters strictly.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "auth/principal.hpp"
#include "cuffwatch/common/error.hpp"
#include "http/types.hpp"

namespace cuffwatch::server {

// The error of a bad query parameter: 400 invalid_query naming the parameter.
common::Error invalid_query(const std::string& name, const std::string& message);

struct RequestContext {
  const Request& request;
  std::string path;
  std::multimap<std::string, std::string> query;
  std::vector<std::int64_t> params;
  std::optional<auth::Principal> principal;
  std::string bearer;   // the raw token of this request (never logged)
  std::vector<std::string> names;   // the route's {name} segments, in order

  const std::string& name(std::size_t i) const { return names.at(i); }

  const auth::Principal& who() const { return *principal; }
  std::int64_t param(std::size_t i) const { return params.at(i); }

  // Query parameters: each may appear once; anything not in `allowed` is an error (invalid_query).
  void allow_query(std::initializer_list<const char*> allowed) const;
  std::optional<std::string> query_string(const std::string& name, std::size_t max_length = 200) const;
  // The `cursor` parameter decoded for a list sorted by `sort` (invalid_cursor when it does not fit).
  std::optional<store::Keyset> query_cursor(const std::string& sort) const;
  std::optional<std::int64_t> query_int(const std::string& name, std::int64_t min, std::int64_t max) const;
  std::optional<bool> query_bool(const std::string& name) const;
  // A finite decimal number in [min, max] (invalid_query naming the parameter otherwise).
  std::optional<double> query_double(const std::string& name, double min, double max) const;
  // ISO-8601 time parameter, normalised to the stored form.
  std::optional<std::string> query_time(const std::string& name) const;
  int query_limit() const;   // limit: 1..200, default 50
};

}  // namespace cuffwatch::server
