// libFuzzer target: any byte string handed to the scenario parser is either a valid scenario or
// a ScenarioError with a one-line message; never a crash, a hang, or a sanitizer report.
#include "nmpc/scenario/scenario.hpp"

#include <cstdint>
#include <cstdlib>
#include <string>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  nmpc::ScenarioLimits limits;
  limits.max_horizon = 200;  // keep valid inputs cheap to construct
  try {
    const nmpc::Scenario s = nmpc::parse_scenario(text, "fuzz.toml", limits);
    // A scenario that parsed must describe a consistent problem.
    if (s.problem.N < 1 || s.problem.N > limits.max_horizon || !(s.problem.Ts > 0.0) ||
        s.x0.size() != s.problem.nx())
      std::abort();
  } catch (const nmpc::ScenarioError& e) {
    const std::string msg = e.what();
    if (msg.empty() || msg.find('\n') != std::string::npos) std::abort();
  }
  return 0;
}
