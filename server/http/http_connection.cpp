#include "http/http_connection.hpp"

#include <boost/asio/dispatch.hpp>
#include <boost/asio/post.hpp>
#include <boost/beast/http/read.hpp>
#include <boost/beast/http/write.hpp>

#include "http/http_server.hpp"

namespace cuffwatch::server {

namespace asio = boost::asio;

HttpConnection::HttpConnection(asio::ip::tcp::socket socket, App& app, ConnectionTracker& tracker, asio::thread_pool& blocking)
    : stream_(std::move(socket)), app_(app), tracker_(tracker), blocking_(blocking) {}

HttpConnection::~HttpConnection() { tracker_.remove(this); }

void HttpConnection::start() {
  asio::dispatch(stream_.get_executor(), [self = shared_from_this()] { self->read_request(); });
}

void HttpConnection::refuse() {
  asio::dispatch(stream_.get_executor(), [self = shared_from_this()] {
    self->busy_ = true;
    self->send(self->app_.reject(nullptr, http::status::service_unavailable, "unavailable", "too many connections; try again shortly"));
  });
}

void HttpConnection::close_if_idle() {
  // Cancelling the pending read lets on_read close the connection, once (a second read on the stream would be
  // a second pending operation of the same kind, which Beast does not allow).
  asio::post(stream_.get_executor(), [self = shared_from_this()] {
    if (!self->busy_ && !self->closing_) {
      beast::error_code ec;
      self->stream_.socket().cancel(ec);
    }
  });
}

void HttpConnection::read_request() {
  const auto& cfg = app_.config().server;
  parser_.emplace();
  parser_->header_limit(static_cast<std::uint32_t>(cfg.header_limit_bytes));
  // Beast checks a Content-Length against the limit while parsing the header, before the route is known: start
  // with the largest limit of any route, and narrow it to the route's once the header is in.
  body_limit_ = app_.max_body_limit();
  parser_->body_limit(body_limit_);
  stream_.expires_after(std::chrono::seconds(cfg.read_timeout_seconds));
  // The header first: the route it names decides how large a body may be (model uploads take more).
  http::async_read_header(stream_, buffer_, *parser_,
                          [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_header(ec); });
}

void HttpConnection::on_header(beast::error_code ec) {
  if (ec) return on_read(ec);
  body_limit_ = app_.body_limit(parser_->get());
  if (const auto length = parser_->content_length(); length && *length > body_limit_) return on_read(http::error::body_limit);
  parser_->body_limit(body_limit_);   // chunked bodies are checked as they arrive
  http::async_read(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code e, std::size_t) { self->on_read(e); });
}

void HttpConnection::on_read(beast::error_code ec) {
  if (ec == http::error::end_of_stream || ec == beast::error::timeout || ec == asio::error::operation_aborted ||
      ec == asio::error::connection_reset || ec == asio::error::eof) {
    // On a timeout Beast has already closed the socket: a slow or idle client is dropped without an answer.
    return close();
  }
  if (ec) {
    busy_ = true;
    const Request* partial = parser_->is_header_done() ? &parser_->get() : nullptr;
    if (ec == http::error::body_limit)
      return send(app_.reject(partial, http::status::payload_too_large, "body_too_large",
                              "the request body is larger than " + std::to_string(body_limit_) + " bytes"));
    if (ec == http::error::header_limit)
      return send(app_.reject(nullptr, http::status::request_header_fields_too_large, "headers_too_large", "the request headers are too large"));
    return send(app_.reject(nullptr, http::status::bad_request, "malformed_request", "the request is not valid HTTP/1.1"));
  }
  busy_ = true;
  stream_.expires_never();
  auto req = std::make_shared<Request>(parser_->release());
  if (app_.draining()) return send(app_.reject(req.get(), http::status::service_unavailable, "unavailable", "the server is shutting down"));
  RouteMatch match = app_.route(*req);
  if (match.route && match.route->blocking) {
    // Slow work (password hashing) runs off the I/O threads so other clients are not held up.
    asio::post(blocking_, [self = shared_from_this(), req, match = std::move(match)] {
      Response res = self->app_.handle(*req, match);
      asio::post(self->stream_.get_executor(), [self, res = std::move(res)]() mutable { self->send(std::move(res)); });
    });
    return;
  }
  send(app_.handle(*req, match));
}

void HttpConnection::send(Response res) {
  response_ = std::move(res);
  const bool keep_alive = response_.keep_alive();
  stream_.expires_after(std::chrono::seconds(app_.config().server.read_timeout_seconds));
  http::async_write(stream_, response_, [self = shared_from_this(), keep_alive](beast::error_code ec, std::size_t) {
    self->on_write(ec, keep_alive);
  });
}

void HttpConnection::on_write(beast::error_code ec, bool keep_alive) {
  busy_ = false;
  if (ec || !keep_alive || app_.draining()) return close();
  response_ = {};
  read_request();
}

void HttpConnection::close() {
  if (closing_) return;
  closing_ = true;
  // Lingering close: stop sending, then read and discard what the client still sends (e.g. the rest of a
  // refused oversized body) for a moment, so the client reads our response instead of a connection reset.
  beast::error_code ec;
  stream_.socket().shutdown(asio::ip::tcp::socket::shutdown_send, ec);
  if (ec) return stream_.socket().close(ec), void();
  stream_.expires_after(std::chrono::seconds(2));
  drain();
}

void HttpConnection::drain() {
  stream_.async_read_some(asio::buffer(discard_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
    if (!ec) return self->drain();
    beast::error_code ignored;
    self->stream_.socket().close(ignored);
  });
}

}  // namespace cuffwatch::server
