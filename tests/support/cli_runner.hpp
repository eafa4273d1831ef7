// Runs the real `nmpc` program from the tests (SPEC.md's command-line contract).
#pragma once

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <sys/wait.h>
#include <unistd.h>

namespace nmpc::test {

namespace fs = std::filesystem;

struct Outcome {
  int exit_code = -1;
  std::string out, err;
};

/// Runs the program with arguments (a shell-quoted string), capturing stdout and stderr;
/// `env` (as "NAME=value ...") is set for the program alone.
inline Outcome nmpc(const std::string& args, const std::string& env = "") {
  static int calls = 0;
  const fs::path err_file = fs::temp_directory_path() / ("nmpc_cli_test_" + std::to_string(::getpid()) + "_" +
                                                         std::to_string(++calls) + ".err");
  const std::string cmd = (env.empty() ? std::string() : "env " + env + " ") + std::string(NMPC_CLI) + " " + args +
                          " 2>" + err_file.string() + " </dev/null";
  Outcome o;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) return o;
  std::array<char, 4096> buf;
  for (size_t n; (n = std::fread(buf.data(), 1, buf.size(), p)) > 0;) o.out.append(buf.data(), n);
  const int status = ::pclose(p);
  o.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  std::ifstream e(err_file);
  o.err.assign(std::istreambuf_iterator<char>(e), {});
  fs::remove(err_file);
  return o;
}

/// examples/NAME in the source tree.
inline std::string example(const std::string& name) { return std::string(NMPC_SOURCE_DIR) + "/examples/" + name; }

/// A path under the temporary directory, removed if it exists.
inline fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("nmpc_cli_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

}  // namespace nmpc::test
