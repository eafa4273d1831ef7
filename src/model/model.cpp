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

std::vector<std::string> builtin_model_names() { return {"van-der-pol", "cstr"}; }

std::unique_ptr<Model> make_builtin_model(const std::string& name) {
  if (name == "van-der-pol") return std::make_unique<OdeModel<problems::VanDerPol>>();
  if (name == "cstr") return std::make_unique<OdeModel<problems::Cstr>>();
  throw SetupError("unknown model '" + name + "' (built-in models: van-der-pol, cstr)");
}

}  // namespace nmpc
