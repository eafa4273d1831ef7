// Running another program without a shell: the arguments go to it as they are, so no character
// of a path or of a file's content is ever interpreted by a shell.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace nmpc {

struct ProcessResult {
  bool started = false;    ///< false: the program could not be started (error says why)
  bool timed_out = false;  ///< stopped (SIGKILL) after the time limit
  int exit_code = -1;      ///< the exit status, or -1 when it did not exit normally
  int signal = 0;          ///< the signal that ended it, if one did
  std::string error;       ///< why it could not be started
};

/// Runs argv[0] (looked up on PATH when it has no '/') with the arguments argv[1..], its standard
/// output to `stdout_path` and its standard error to `stderr_path` (empty: /dev/null; the same path:
/// both into one file), standard input from /dev/null, waiting at most `timeout_s` seconds.
ProcessResult run_process(const std::vector<std::string>& argv, const std::filesystem::path& stdout_path,
                          const std::filesystem::path& stderr_path, double timeout_s);

}  // namespace nmpc
