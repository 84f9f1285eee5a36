#include "services/monitor/metrics_http.h"

#include <httplib.h>

#include <fmt/format.h>

namespace rdar::monitor {

MetricsHttpServer::MetricsHttpServer() : server_(std::make_unique<httplib::Server>()) {}

MetricsHttpServer::~MetricsHttpServer() {
  server_->stop();
  if (thread_.joinable()) thread_.join();
}

Result<std::unique_ptr<MetricsHttpServer>> MetricsHttpServer::Start(const std::string& bind_address, int port) {
  if (port < 1 || port > 65535) return Status::InvalidArgument(fmt::format("metrics port {} out of range 1..65535", port));
  std::unique_ptr<MetricsHttpServer> s(new MetricsHttpServer());
  MetricsHttpServer* self = s.get();
  s->server_->Get("/metrics", [self](const httplib::Request&, httplib::Response& res) {
    std::string body;
    {
      std::lock_guard<std::mutex> l(self->mu_);
      body = self->body_;
    }
    res.set_content(body, "text/plain; version=0.0.4; charset=utf-8");
  });
  s->server_->Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_content("RDAR monitor: Prometheus metrics at /metrics\n", "text/plain");
  });
  if (!s->server_->bind_to_port(bind_address.c_str(), port)) {
    return Status::Unavailable(fmt::format("cannot serve metrics on {}:{} (port in use or address not local)", bind_address, port));
  }
  s->port_ = port;
  s->thread_ = std::thread([self] { self->server_->listen_after_bind(); });
  return s;
}

void MetricsHttpServer::Publish(std::string text) {
  std::lock_guard<std::mutex> l(mu_);
  body_ = std::move(text);
}

}  // namespace rdar::monitor
