// One client connection: reads requests with Beast's parser under the configured limits, hands each to
// the App (on the I/O thread, or on the blocking pool for slow handlers), writes the response, repeats.
#pragma once

#include <array>
#include <memory>
#include <optional>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/beast/core/flat_buffer.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/http/parser.hpp>

#include "app.hpp"
#include "http/types.hpp"

namespace cuffwatch::server {

class ConnectionTracker;

class HttpConnection : public std::enable_shared_from_this<HttpConnection> {
 public:
  HttpConnection(boost::asio::ip::tcp::socket socket, App& app, ConnectionTracker& tracker, boost::asio::thread_pool& blocking);
  ~HttpConnection();

  void start();
  // Answers 503 and closes (the connection cap is reached).
  void refuse();
  // Closes the connection if it is waiting for a request (used by shutdown).
  void close_if_idle();

 private:
  void read_request();
  void on_header(beast::error_code ec);
  void on_read(beast::error_code ec);
  void send(Response res);
  void on_write(beast::error_code ec, bool keep_alive);
  void close();
  void drain();

  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  Response response_;
  App& app_;
  ConnectionTracker& tracker_;
  boost::asio::thread_pool& blocking_;
  std::array<char, 16384> discard_{};
  std::uint64_t body_limit_ = 0;   // of the request being read: its route's, decided once the header is in
  bool busy_ = false;   // between a complete request and the end of its response (strand-confined)
  bool closing_ = false;  // close() has started (strand-confined)
};

}  // namespace cuffwatch::server
