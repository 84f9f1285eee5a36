// Runs an external program (SUMO's Python tools) from an argv — no shell, so no quoting of paths —
// and reports how it ended, its output captured. The interface is the seam through which tests
// check the command lines built and make a program fail. Thread-safety: ProcessRunner keeps no
// state, Run may be called from several threads; fakes say their own.
#pragma once

#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar::sim {

struct CommandResult {
  int exit_code = 0;   // the program's exit status; 128 + signal number when a signal ended it
  std::string output;  // what it wrote to stdout and stderr, interleaved
};

class CommandRunner {
 public:
  virtual ~CommandRunner() = default;
  // Runs argv[0] (looked up on PATH) with arguments argv[1..], stdin from /dev/null, in this
  // process's environment and working folder, and waits for it. A non-zero exit is a result, not
  // an error; the error kinds are for a program that could not be run at all: InvalidArgument
  // (empty argv), NotFound (no such program), IoError (spawning or reading failed).
  virtual Result<CommandResult> Run(const std::vector<std::string>& argv) = 0;
};

// The real runner: posix_spawnp, output through a pipe.
class ProcessRunner final : public CommandRunner {
 public:
  Result<CommandResult> Run(const std::vector<std::string>& argv) override;
};

// argv joined with spaces, for messages.
std::string CommandLine(const std::vector<std::string>& argv);

}  // namespace rdar::sim
