// Short names for the Beast types every part of the server speaks in.
#pragma once

#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

namespace cuffwatch::server {

namespace beast = boost::beast;
namespace http = boost::beast::http;

using Request = http::request<http::string_body>;
using Response = http::response<http::string_body>;

}  // namespace cuffwatch::server
