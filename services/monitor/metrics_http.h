// The monitor's Prometheus endpoint: an HTTP server (cpp-httplib, Debian's libcpp-httplib) on its
// own thread that answers GET /metrics with the latest text handed to Publish(). The DDS loop
// renders; the server only copies a string. Thread-safe: Publish() from any thread while serving.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "common/core/status.h"

namespace httplib {
class Server;
}

namespace rdar::monitor {

class MetricsHttpServer {
 public:
  // Binds bind_address:port (port 1..65535) and starts serving. Unavailable naming the address
  // when it cannot bind (port in use, address not local).
  static Result<std::unique_ptr<MetricsHttpServer>> Start(const std::string& bind_address, int port);
  ~MetricsHttpServer();  // stops the server and joins its thread

  // Replaces the body served at /metrics.
  void Publish(std::string text);
  int port() const { return port_; }

 private:
  MetricsHttpServer();
  std::unique_ptr<httplib::Server> server_;
  std::thread thread_;
  int port_ = 0;
  std::mutex mu_;
  std::string body_;
};

}  // namespace rdar::monitor
