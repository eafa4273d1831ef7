#include "nmpc/model/model.hpp"

#include "nmpc/problems/cstr.hpp"
#include "nmpc/problems/van_der_pol.hpp"

#include <algorithm>

namespace nmpc {

void Model::set_parameter(const std::string& name, double value) {
  const auto& names = info_.parameter_names;
  auto it = std::find(names.begin(), names.end(), name);
  if (it == names.end()) {
    std::string known;
    for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
    throw SetupError("model '" + info_.name + "' has no parameter '" + name + "' (parameters: " +
                     (known.empty() ? "none" : known) + ")");
  }
  info_.parameter_values[static_cast<size_t>(it - names.begin())] = value;
}

double Model::parameter(const std::string& name) const {
  const auto& names = info_.parameter_names;
  auto it = std::find(names.begin(), names.end(), name);
  if (it == names.end()) throw SetupError("model '" + info_.name + "' has no parameter '" + name + "'");
  return info_.parameter_values[static_cast<size_t>(it - names.begin())];
}

void Model::rename(const std::vector<std::string>& state_names, const std::vector<std::string>& control_names) {
  const auto check = [](const char* what, const std::vector<std::string>& names, int n) {
    if (static_cast<int>(names.size()) != n)
      throw SetupError(std::string(what) + ": expected " + std::to_string(n) + " names, got " +
                       std::to_string(names.size()));
    for (size_t i = 0; i < names.size(); ++i)
      if (names[i].empty()) throw SetupError(std::string(what) + "[" + std::to_string(i + 1) + "]: must not be empty");
  };
  check("state_names", state_names, nx());
  check("control_names", control_names, nu());
  info_.state_names = state_names;
  info_.control_names = control_names;
}

std::vector<std::string> builtin_model_names() { return {"van-der-pol", "cstr"}; }

std::unique_ptr<Model> make_builtin_model(const std::string& name) {
  if (name == "van-der-pol") return std::make_unique<OdeModel<problems::VanDerPol>>();
  if (name == "cstr") return std::make_unique<OdeModel<problems::Cstr>>();
  throw SetupError("unknown model '" + name + "' (built-in models: van-der-pol, cstr)");
}

}  // namespace nmpc
