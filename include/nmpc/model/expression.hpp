// The expression language of text models (SPEC.md, "Text models"): a parser into an expression
// graph, and an evaluator of that graph on doubles.
//
// The parser is the security boundary of text models: an expression becomes nodes of a closed set
// of operations (numbers, names resolved to states, controls or parameters, + - * / ^, unary
// minus, and the functions below) or it is refused. Nothing of the text survives as text: the
// code generator (text_model.hpp) writes C++ from the nodes only.
//
//     ExpressionGraph g;
//     NameResolver names = ...;                 // "x1" -> g.leaf(NodeOp::State, 0), ...
//     int root = parse_expression("(1 - x2^2)*x1 - x2 + u", names, g);   // throws ExpressionError
//
// Grammar: sums of products of powers, `^` right-associative and binding tighter than unary minus
// (`-x^2` is `-(x^2)`, `2^-1` is 2^(-1)); decimal numbers (`2`, `.5`, `1e-3`); identifiers;
// parentheses; calls of the functions below. The parser works with explicit stacks (shunting
// yard), so no nesting depth can overflow the call stack.
//
// The graph is hash-consed (an identical subexpression is one node) and folds operations on
// numbers; a power with a whole-number exponent becomes PowInt (a product: exact at 0, as x*x).
// Nodes are created after their operands, so their index order is a topological order.
#pragma once

#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace nmpc {

enum class NodeOp : std::uint8_t {
  // leaves
  Constant, State, Control, Parameter,
  // unary
  Neg, Sin, Cos, Tan, Asin, Acos, Atan, Sinh, Cosh, Tanh, Exp, Log, Log10, Sqrt, Abs,
  PowInt,  ///< a ^ exponent, exponent a whole number (ExpressionNode::index)
  // binary
  Add, Sub, Mul, Div, Pow, Atan2, Min, Max,
};

/// The function names of the language with their number of arguments.
struct FunctionInfo {
  const char* name;
  NodeOp op;
  int arity;
};
const std::vector<FunctionInfo>& expression_functions();
/// True for the names of the language's functions and for `pi`: no state, control, parameter or
/// definition may take them.
bool is_reserved_name(std::string_view name);
/// True for a name of the form [A-Za-z_][A-Za-z0-9_]*.
bool is_identifier(std::string_view name);

struct ExpressionNode {
  NodeOp op = NodeOp::Constant;
  int a = -1, b = -1;  ///< operands (node indices), -1 when absent
  int index = 0;       ///< State/Control/Parameter: which one; PowInt: the exponent
  double value = 0.0;  ///< Constant
  bool varying = false;  ///< depends on a state or control (else on numbers and parameters only)
};

/// A hash-consed DAG of expression nodes.
class ExpressionGraph {
 public:
  /// A leaf: State, Control or Parameter `index`.
  int leaf(NodeOp op, int index);
  int constant(double value);
  int unary(NodeOp op, int a);
  int power_int(int a, int exponent);
  int binary(NodeOp op, int a, int b);

  const ExpressionNode& node(int i) const { return nodes_[static_cast<size_t>(i)]; }
  int size() const { return static_cast<int>(nodes_.size()); }
  const std::vector<ExpressionNode>& nodes() const { return nodes_; }

 private:
  int add(const ExpressionNode& n);
  std::vector<ExpressionNode> nodes_;
  std::unordered_map<std::string, int> index_;  // structural key -> node
};

/// A malformed expression: `column` is 1-based in the expression's text (0: the whole text).
class ExpressionError : public std::runtime_error {
 public:
  ExpressionError(int column, const std::string& what) : std::runtime_error(what), column_(column) {}
  int column() const { return column_; }

 private:
  int column_;
};

/// Maps a name of the expression to a node of the graph; returns -1 for an unknown name.
using NameResolver = std::function<int(std::string_view name)>;
/// Proposes a correction for an unknown name ("" for none), for the error message.
using NameSuggester = std::function<std::string(std::string_view name)>;

/// Parses `text` into `graph`, returning the root node. Throws ExpressionError for a malformed
/// text, an unknown name, a wrong number of arguments or a constant subexpression that is not
/// finite (as 1/0 or log(-1)).
int parse_expression(std::string_view text, const NameResolver& resolve, ExpressionGraph& graph,
                     const NameSuggester& suggest = {});

/// The names an expression refers to, in order of first appearance, without `pi` and function
/// names: what it depends on (for ordering definitions). Throws ExpressionError as parse_expression.
std::vector<std::string> referenced_names(std::string_view text);

/// Evaluates every node of the graph at (x, u, p); `values` receives one value per node.
void evaluate_graph(const ExpressionGraph& graph, const double* x, const double* u, const double* p,
                    std::vector<double>& values);

/// The value of a unary or binary operation on doubles, exactly as generated code computes it.
double apply_op(NodeOp op, double a, double b = 0.0, int exponent = 0);

}  // namespace nmpc
