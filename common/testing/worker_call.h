// One request → answer with a sim_worker (or a stand-in) over its best-effort command topics, for
// tests and benchmarks that drive a worker themselves, as the actor's endpoint does
// (services/actor/dds_endpoint.h): the command is written, and written again unchanged after each
// `resend_s` without its answer; the worker answers a repeated request_seq from its last answer, so
// nothing is done twice. Not thread-safe: one caller per writer/reader pair.
#pragma once

#include <algorithm>
#include <chrono>

namespace rdar::testing {

// Writes `cmd` on `w` and takes answers from `r` into *out until the one with cmd's actor_id and
// request_seq (earlier answers are dropped). True when it came; false after timeout_s, or when a
// write is refused. CmdWriter / ObsReader: transport::Writer / transport::Reader of the two topics.
// `write_s` (optional): the first write's time is added to it (seconds).
template <typename CmdWriter, typename ObsReader, typename Cmd, typename Obs>
bool CallWorker(CmdWriter& w, ObsReader& r, const Cmd& cmd, Obs* out, double timeout_s, double resend_s = 0.5,
                double* write_s = nullptr) {
  using Clock = std::chrono::steady_clock;
  const auto secs = [](double s) { return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s)); };
  const auto sent = Clock::now();
  if (!w.Write(cmd).ok()) return false;
  if (write_s) *write_s += std::chrono::duration<double>(Clock::now() - sent).count();
  const auto end = Clock::now() + secs(timeout_s);
  auto resend_at = Clock::now() + secs(resend_s);
  for (auto now = Clock::now(); now < end; now = Clock::now()) {
    const double wait_s = std::chrono::duration<double>(std::min(end, resend_at) - now).count();
    if (r.Wait(std::max(wait_s, 1e-3)))
      while (r.Take(out))
        if (out->actor_id() == cmd.actor_id() && out->request_seq() == cmd.request_seq()) return true;
    if (Clock::now() >= resend_at) {
      if (!w.Write(cmd).ok()) return false;
      resend_at = Clock::now() + secs(resend_s);
    }
  }
  return false;
}

}  // namespace rdar::testing
