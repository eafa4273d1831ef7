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
  // A text model is parsed, validated and turned into its graph; compiling it runs the C++
  // compiler (seconds), which fuzz_expression and the tests cover instead.
  limits.build_text_model = [](const nmpc::TextModelGraph& g, nmpc::JitLoad&) -> std::unique_ptr<nmpc::Model> {
    if (g.outputs.size() != g.info.state_names.size()) std::abort();
    throw nmpc::SetupError("fuzzing: a valid text model, not compiled");
  };
  limits.build_text_function = [](const nmpc::TextModelGraph& g,
                                  nmpc::JitLoad&) -> std::unique_ptr<nmpc::StageFunction> {
    if (g.outputs.empty()) std::abort();
    throw nmpc::SetupError("fuzzing: valid constraints, not compiled");
  };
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
