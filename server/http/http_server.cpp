#include "http/http_server.hpp"

#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>

#include "cuffwatch/common/log.hpp"
#include "http/http_connection.hpp"

namespace cuffwatch::server {

namespace asio = boost::asio;
using asio::ip::tcp;

void ConnectionTracker::add(const std::shared_ptr<HttpConnection>& c) {
  std::lock_guard lock(mutex_);
  std::erase_if(connections_, [](const auto& w) { return w.expired(); });
  connections_.push_back(c);
  ++count_;
}

void ConnectionTracker::remove(const HttpConnection*) { --count_; }

void ConnectionTracker::close_idle() {
  std::lock_guard lock(mutex_);
  for (auto& w : connections_)
    if (auto c = w.lock()) c->close_if_idle();
}

HttpServer::HttpServer(App& app, int io_threads, int blocking_threads)
    : app_(app), tracker_(), ioc_(io_threads), blocking_(static_cast<std::size_t>(blocking_threads)), acceptor_(ioc_), signals_(ioc_, SIGINT, SIGTERM),
      io_threads_(io_threads) {}

HttpServer::~HttpServer() { blocking_.join(); }

unsigned short HttpServer::listen(const std::string& host, unsigned short port) {
  beast::error_code ec;
  const auto address = asio::ip::make_address(host == "localhost" ? "127.0.0.1" : host, ec);
  if (ec) throw std::runtime_error("server.host '" + host + "' is not an IP address");
  const tcp::endpoint endpoint(address, port);
  acceptor_.open(endpoint.protocol());
  acceptor_.set_option(asio::socket_base::reuse_address(true));
  acceptor_.bind(endpoint, ec);
  if (ec) throw std::runtime_error("cannot listen on " + host + ":" + std::to_string(port) + ": " + ec.message());
  acceptor_.listen(asio::socket_base::max_listen_connections);
  return acceptor_.local_endpoint().port();
}

void HttpServer::accept_next() {
  acceptor_.async_accept(asio::make_strand(ioc_), [this](beast::error_code ec, tcp::socket socket) {
    if (ec) {
      if (!acceptor_.is_open()) return;
      common::log_warn("accept failed", {{"error", ec.message()}});
      // Out of file descriptors (or similar): back off instead of spinning on the failing accept.
      auto timer = std::make_shared<asio::steady_timer>(ioc_, std::chrono::milliseconds(100));
      timer->async_wait([this, timer](beast::error_code) {
        if (acceptor_.is_open()) accept_next();
      });
      return;
    } else {
      auto conn = std::make_shared<HttpConnection>(std::move(socket), app_, tracker_, blocking_);
      const bool full = tracker_.count() >= static_cast<std::size_t>(app_.config().server.max_connections);
      tracker_.add(conn);
      full ? conn->refuse() : conn->start();
    }
    if (acceptor_.is_open()) accept_next();
  });
}

void HttpServer::begin_shutdown() {
  if (stopping_.exchange(true)) return;
  common::log_info("shutting down: draining connections");
  app_.set_draining();
  beast::error_code ec;
  acceptor_.close(ec);
  tracker_.close_idle();
  // Poll until the busy connections are done or the grace period is over.
  auto timer = std::make_shared<asio::steady_timer>(ioc_);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(app_.config().server.shutdown_grace_seconds);
  auto poll = std::make_shared<std::function<void()>>();
  *poll = [this, timer, deadline, poll] {
    if (tracker_.count() == 0 || std::chrono::steady_clock::now() >= deadline) {
      if (tracker_.count() != 0) common::log_warn("shutdown grace period over", {{"open_connections", tracker_.count()}});
      ioc_.stop();
      *poll = nullptr;  // break the self-reference
      return;
    }
    tracker_.close_idle();
    timer->expires_after(std::chrono::milliseconds(20));
    timer->async_wait([poll](beast::error_code) { if (*poll) (*poll)(); });
  };
  (*poll)();
}

void HttpServer::stop() {
  asio::post(ioc_, [this] { begin_shutdown(); });
}

void HttpServer::run() {
  signals_.async_wait([this](beast::error_code ec, int signal) {
    if (!ec) {
      common::log_info("signal received", {{"signal", signal}});
      begin_shutdown();
    }
  });
  accept_next();
  std::vector<std::thread> threads;
  for (int i = 1; i < io_threads_; ++i) threads.emplace_back([this] { ioc_.run(); });
  ioc_.run();
  for (auto& t : threads) t.join();
  blocking_.join();
}

}  // namespace cuffwatch::server
