// The HTTP listener and its connections (Boost.Beast, async, a thread pool sized to the cores):
// limits on headers, bodies, read time and connection count, and a graceful drain on SIGINT/SIGTERM.
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/thread_pool.hpp>

#include "app.hpp"

namespace cuffwatch::server {

class HttpConnection;

// Knows every open connection, so a shutdown can close the idle ones and wait for the busy ones.
class ConnectionTracker {
 public:
  void add(const std::shared_ptr<HttpConnection>& c);
  void remove(const HttpConnection* c);
  std::size_t count() const { return count_.load(); }
  void close_idle();

 private:
  std::mutex mutex_;
  std::vector<std::weak_ptr<HttpConnection>> connections_;
  std::atomic<std::size_t> count_{0};
};

class HttpServer {
 public:
  HttpServer(App& app, int io_threads, int blocking_threads);
  ~HttpServer();

  // Binds and listens; returns the bound port (the one the OS chose for port 0).
  unsigned short listen(const std::string& host, unsigned short port);
  // Serves until SIGINT/SIGTERM (or stop()), then drains: no new connections, idle ones closed, busy ones
  // finish their request, up to shutdown_grace_seconds. Returns when every thread is done.
  void run();
  void stop();

 private:
  void accept_next();
  void begin_shutdown();

  App& app_;
  // Declared before the io_context: connections destroyed with its pending handlers still report to it.
  ConnectionTracker tracker_;
  boost::asio::io_context ioc_;
  boost::asio::thread_pool blocking_;
  boost::asio::ip::tcp::acceptor acceptor_;
  boost::asio::signal_set signals_;
  int io_threads_;
  std::atomic<bool> stopping_{false};
};

}  // namespace cuffwatch::server
