#include "common/sim/scenario_files.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <mutex>
#include <sstream>
#include <unordered_map>
#include <vector>

#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include "common/core/hash.h"

namespace rdar::sim {
namespace fs = std::filesystem;

namespace {

bool EndsWith(const std::string& s, const std::string& e) {
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

std::vector<std::string> SplitList(const std::string& v) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : v) {
    if (c == ',' || c == ' ' || c == '\t' || c == '\n') {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

std::string ConfigValue(const std::string& text, const std::string& key) {
  std::smatch m;
  if (std::regex_search(text, m, std::regex("<" + key + "\\s+value=\"([^\"]*)\""))) return m[1].str();
  return "";
}

}  // namespace

std::string ReadTextFile(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

uint64_t FileContentHash(const std::string& path) {
  struct Entry {
    uintmax_t size;
    fs::file_time_type mtime;
    uint64_t hash;
  };
  static std::mutex mu;
  static std::unordered_map<std::string, Entry> memo;
  std::error_code ec;
  const std::string abs = fs::absolute(path, ec).lexically_normal().string();
  const uintmax_t size = fs::file_size(abs, ec);
  if (ec) return 0;
  const fs::file_time_type mtime = fs::last_write_time(abs, ec);
  if (ec) return 0;
  {
    std::lock_guard<std::mutex> lock(mu);
    auto it = memo.find(abs);
    if (it != memo.end() && it->second.size == size && it->second.mtime == mtime) return it->second.hash;
  }
  std::ifstream f(abs, std::ios::binary);
  if (!f) return 0;
  uint64_t h = Fnv1aInt64(static_cast<int64_t>(size));
  std::vector<char> buf(1 << 16);
  while (f) {
    f.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    h = Fnv1aBytes(buf.data(), static_cast<size_t>(f.gcount()), h);
  }
  std::lock_guard<std::mutex> lock(mu);
  memo[abs] = Entry{size, mtime, h};
  return h;
}

uint64_t ScenarioContentHash(const std::string& scenario) {
  std::vector<std::string> files;
  if (auto r = ResolveScenarioFiles(scenario); r.ok()) {
    if (!r->config.empty()) files.push_back(r->config);
    files.push_back(r->net);
    files.insert(files.end(), r->routes.begin(), r->routes.end());
    files.insert(files.end(), r->additional.begin(), r->additional.end());
  } else {
    std::error_code ec;
    if (fs::is_directory(scenario, ec)) {
      for (const auto& entry : fs::directory_iterator(scenario, ec))
        if (entry.is_regular_file(ec)) files.push_back(entry.path().string());
      std::sort(files.begin(), files.end());
    } else {
      files = SplitList(scenario);
    }
  }
  uint64_t h = kFnv1aOffset;
  bool any = false;
  for (const std::string& f : files) {
    const uint64_t fh = FileContentHash(f);
    if (fh == 0) continue;
    any = true;
    h = Fnv1aInt64(static_cast<int64_t>(fh), h);
  }
  return any ? h : 0;
}

Result<ScenarioFiles> ResolveScenarioFiles(const std::string& scenario) {
  if (scenario.empty()) return Status::InvalidArgument("empty scenario name");
  std::string sc = scenario;
  std::error_code ec;
  if (fs::is_directory(sc, ec)) {
    sc = (fs::path(sc) / "scenario.sumocfg").string();
    if (!fs::exists(sc, ec)) return Status::NotFound(fmt::format("scenario folder '{}' has no scenario.sumocfg", scenario));
  }
  ScenarioFiles f;
  auto must_exist = [&ec](const std::string& file, const std::string& role) -> Status {
    if (!fs::exists(file, ec)) return Status::NotFound(fmt::format("{}{} does not exist", file, role));
    if (fs::is_directory(file, ec)) return Status::InvalidArgument(fmt::format("{}{} is a folder, not a file", file, role));
    return Status::Ok();
  };
  if (EndsWith(sc, ".sumocfg")) {
    RDAR_RETURN_IF_ERROR(must_exist(sc, " (scenario config)"));
    f.config = fs::absolute(sc, ec).lexically_normal().string();
    const std::string text = ReadTextFile(sc);
    if (text.find("<configuration") == std::string::npos && text.find("<sumoConfiguration") == std::string::npos)
      return Status::InvalidArgument(fmt::format("{}: not a SUMO configuration (no <configuration> element)", sc));
    const fs::path dir = fs::path(f.config).parent_path();
    auto resolve = [&dir](const std::string& p) { return fs::path(p).is_absolute() ? p : (dir / p).lexically_normal().string(); };
    const std::string net = ConfigValue(text, "net-file");
    if (net.empty()) return Status::InvalidArgument(fmt::format("{}: no <net-file> given", sc));
    f.net = resolve(net);
    RDAR_RETURN_IF_ERROR(must_exist(f.net, fmt::format(" (net-file of {})", sc)));
    for (const std::string& r : SplitList(ConfigValue(text, "route-files"))) {
      f.routes.push_back(resolve(r));
      RDAR_RETURN_IF_ERROR(must_exist(f.routes.back(), fmt::format(" (route-files of {})", sc)));
    }
    for (const std::string& a : SplitList(ConfigValue(text, "additional-files"))) {
      f.additional.push_back(resolve(a));
      RDAR_RETURN_IF_ERROR(must_exist(f.additional.back(), fmt::format(" (additional-files of {})", sc)));
    }
    const std::string begin = ConfigValue(text, "begin");
    if (!begin.empty()) f.begin_s = std::atof(begin.c_str());
    return f;
  }
  std::vector<std::string> parts;
  std::stringstream ss(sc);
  for (std::string p; std::getline(ss, p, ',');)
    if (!p.empty()) parts.push_back(p);
  if (parts.empty()) return Status::InvalidArgument(fmt::format("scenario '{}' names no file", scenario));
  for (size_t i = 0; i < parts.size(); ++i) {
    RDAR_RETURN_IF_ERROR(must_exist(parts[i], i == 0 ? " (net file)" : " (route file)"));
    const std::string abs = fs::absolute(parts[i], ec).lexically_normal().string();
    if (i == 0) f.net = abs;
    else f.routes.push_back(abs);
  }
  return f;
}

Status ScenarioArgs(const std::string& scenario, std::vector<std::string>* args) {
  RDAR_ASSIGN_OR_RETURN(ScenarioFiles f, ResolveScenarioFiles(scenario));
  if (!f.config.empty()) {
    *args = {"-c", f.config};
    return Status::Ok();
  }
  *args = {"-n", f.net};
  if (!f.routes.empty()) {
    std::string routes = f.routes[0];
    for (size_t i = 1; i < f.routes.size(); ++i) routes += "," + f.routes[i];
    args->push_back("-r");
    args->push_back(routes);
  }
  return Status::Ok();
}

Status ProbeSumoScenario(const std::string& scenario, double timeout_s) {
  std::vector<std::string> args;
  RDAR_RETURN_IF_ERROR(ScenarioArgs(scenario, &args));
  args.insert(args.end(), {"--no-step-log", "true", "--duration-log.disable", "true", "--no-warnings", "true"});
  int msg[2], err[2];
  if (::pipe(msg) != 0) return Status::IoError(fmt::format("pipe: {}", std::strerror(errno)));
  if (::pipe(err) != 0) {
    ::close(msg[0]);
    ::close(msg[1]);
    return Status::IoError(fmt::format("pipe: {}", std::strerror(errno)));
  }
  const pid_t pid = ::fork();
  if (pid < 0) return Status::IoError(fmt::format("fork: {}", std::strerror(errno)));
  if (pid == 0) {
    // Child: SUMO's messages go to the err pipe (its "Error: …" lines carry the reason), the
    // verdict to the msg pipe.
    ::close(msg[0]);
    ::close(err[0]);
    const int devnull = ::open("/dev/null", O_WRONLY);
    if (devnull >= 0) ::dup2(devnull, 1);
    ::dup2(err[1], 2);
    std::string verdict = "OK";
    try {
      libsumo::Simulation::load(args);
      bool car = false;
      for (const std::string& id : libsumo::Lane::getIDList()) {
        if (id[0] == ':') continue;
        const auto allowed = libsumo::Lane::getAllowed(id);
        const auto disallowed = libsumo::Lane::getDisallowed(id);
        car = allowed.empty() ? std::find(disallowed.begin(), disallowed.end(), "passenger") == disallowed.end()
                              : std::find(allowed.begin(), allowed.end(), "passenger") != allowed.end();
        if (car) break;
      }
      if (!car) verdict = "NOCAR";
      libsumo::Simulation::close();
    } catch (const std::exception& e) {
      verdict = std::string("EXC ") + e.what();
    }
    const ssize_t n = ::write(msg[1], verdict.data(), verdict.size());
    (void)n;
    ::_exit(0);
  }
  ::close(msg[1]);
  ::close(err[1]);
  std::string verdict, errors;
  pollfd fds[2] = {{msg[0], POLLIN, 0}, {err[0], POLLIN, 0}};
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  int open_fds = 2;
  bool timed_out = false;
  while (open_fds > 0) {
    const double left = std::chrono::duration<double>(deadline - std::chrono::steady_clock::now()).count();
    if (left <= 0) {
      timed_out = true;
      break;
    }
    const int n = ::poll(fds, 2, static_cast<int>(std::min(left, 1.0) * 1000) + 1);
    if (n < 0 && errno == EINTR) continue;
    for (int i = 0; i < 2; ++i) {
      if (fds[i].fd < 0 || !(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      char buf[4096];
      const ssize_t r = ::read(fds[i].fd, buf, sizeof buf);
      if (r <= 0) {
        ::close(fds[i].fd);
        fds[i].fd = -1;
        --open_fds;
      } else {
        (i == 0 ? verdict : errors).append(buf, static_cast<size_t>(r));
      }
    }
  }
  if (timed_out) ::kill(pid, SIGKILL);
  for (auto& p : fds)
    if (p.fd >= 0) ::close(p.fd);
  int st = 0;
  ::waitpid(pid, &st, 0);
  const std::string what = args[0] == "-c" ? args[1] : args[1];
  if (timed_out) return Status::Timeout(fmt::format("{}: SUMO did not finish loading it within {:.0f} s", what, timeout_s));
  // SUMO's own "Error: …" lines, joined into one.
  std::string reason;
  std::stringstream es(errors);
  for (std::string line; std::getline(es, line);) {
    if (line.rfind("Error: ", 0) == 0) line = line.substr(7);
    else if (line.rfind("Quitting", 0) == 0 || line.empty()) continue;
    if (reason.size() < 400) reason += (reason.empty() ? "" : " ") + line;
  }
  if (WIFSIGNALED(st)) return Status::Aborted(fmt::format("{}: SUMO crashed while loading it (signal {}){}", what, WTERMSIG(st), reason.empty() ? "" : ": " + reason));
  if (verdict == "OK") return Status::Ok();
  if (verdict == "NOCAR") return Status::InvalidArgument(fmt::format("{}: the network has no lane that passenger cars may use", what));
  std::string exc = verdict.rfind("EXC ", 0) == 0 ? verdict.substr(4) : verdict;
  for (char& c : exc)
    if (c == '\n') c = ' ';
  if (reason.empty() || (exc != "Process Error" && reason.find(exc) == std::string::npos)) reason += (reason.empty() ? "" : " ") + exc;
  return Status::InvalidArgument(fmt::format("{}: SUMO cannot load it: {}", what, reason));
}

}  // namespace rdar::sim
