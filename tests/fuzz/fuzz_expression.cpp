// libFuzzer target: any byte string handed to the text-model expression parser is either parsed
// into a graph (which then evaluates without a crash) or refused with an ExpressionError whose
// column lies inside the text (or just past it); never a crash, a hang, or a sanitizer report.
// The first bytes also choose the names in scope, so that name resolution is exercised.
#include "nmpc/model/expression.hpp"

#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  nmpc::ExpressionGraph graph;
  const auto resolve = [&](std::string_view name) -> int {
    if (name == "x" || name == "x1") return graph.leaf(nmpc::NodeOp::State, 0);
    if (name == "x2") return graph.leaf(nmpc::NodeOp::State, 1);
    if (name == "u") return graph.leaf(nmpc::NodeOp::Control, 0);
    if (name == "k") return graph.leaf(nmpc::NodeOp::Parameter, 0);
    return -1;
  };
  try {
    const int root = nmpc::parse_expression(text, resolve, graph);
    if (root < 0 || root >= graph.size()) std::abort();
    // Operands come before the nodes that use them.
    for (int i = 0; i < graph.size(); ++i) {
      const nmpc::ExpressionNode& n = graph.node(i);
      if (n.a >= i || n.b >= i) std::abort();
    }
    const double x[2] = {0.3, -1.7}, u[1] = {2.0}, p[1] = {0.5};
    std::vector<double> values;
    nmpc::evaluate_graph(graph, x, u, p, values);
    (void)nmpc::referenced_names(text);  // what parses also lists its names
  } catch (const nmpc::ExpressionError& e) {
    if (e.column() < 0 || static_cast<size_t>(e.column()) > size + 1) std::abort();
    if (std::string(e.what()).empty()) std::abort();
  }
  return 0;
}
