#include "nmpc/model/expression.hpp"

#include "nmpc/model/text_model_functions.hpp"

#include <charconv>
#include <cmath>
#include <cstring>
#include <numbers>

namespace nmpc {

const std::vector<FunctionInfo>& expression_functions() {
  static const std::vector<FunctionInfo> f = {
      {"sin", NodeOp::Sin, 1},     {"cos", NodeOp::Cos, 1},     {"tan", NodeOp::Tan, 1},
      {"asin", NodeOp::Asin, 1},   {"acos", NodeOp::Acos, 1},   {"atan", NodeOp::Atan, 1},
      {"sinh", NodeOp::Sinh, 1},   {"cosh", NodeOp::Cosh, 1},   {"tanh", NodeOp::Tanh, 1},
      {"exp", NodeOp::Exp, 1},     {"log", NodeOp::Log, 1},     {"log10", NodeOp::Log10, 1},
      {"sqrt", NodeOp::Sqrt, 1},   {"abs", NodeOp::Abs, 1},     {"atan2", NodeOp::Atan2, 2},
      {"pow", NodeOp::Pow, 2},     {"min", NodeOp::Min, 2},     {"max", NodeOp::Max, 2},
  };
  return f;
}

namespace {

const FunctionInfo* find_function(std::string_view name) {
  for (const FunctionInfo& f : expression_functions())
    if (name == f.name) return &f;
  return nullptr;
}

bool is_binary(NodeOp op) { return op >= NodeOp::Add; }

// The largest |exponent| written as a product; beyond it x^n is pow(x, n).
constexpr int kMaxProductExponent = 64;

}  // namespace

bool is_reserved_name(std::string_view name) { return name == "pi" || find_function(name) != nullptr; }

bool is_identifier(std::string_view name) {
  if (name.empty()) return false;
  const auto alpha = [](char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_'; };
  if (!alpha(name[0])) return false;
  for (char c : name)
    if (!alpha(c) && !(c >= '0' && c <= '9')) return false;
  return true;
}

double apply_op(NodeOp op, double a, double b, int exponent) {
  namespace f = textfn;
  switch (op) {
    case NodeOp::Neg: return -a;
    case NodeOp::Sin: return f::sin(a);
    case NodeOp::Cos: return f::cos(a);
    case NodeOp::Tan: return f::tan(a);
    case NodeOp::Asin: return f::asin(a);
    case NodeOp::Acos: return f::acos(a);
    case NodeOp::Atan: return f::atan(a);
    case NodeOp::Sinh: return f::sinh(a);
    case NodeOp::Cosh: return f::cosh(a);
    case NodeOp::Tanh: return f::tanh(a);
    case NodeOp::Exp: return f::exp(a);
    case NodeOp::Log: return f::log(a);
    case NodeOp::Log10: return f::log10(a);
    case NodeOp::Sqrt: return f::sqrt(a);
    case NodeOp::Abs: return f::abs(a);
    case NodeOp::PowInt: return f::powi(a, exponent);
    case NodeOp::Add: return a + b;
    case NodeOp::Sub: return a - b;
    case NodeOp::Mul: return a * b;
    case NodeOp::Div: return a / b;
    case NodeOp::Pow: return f::pow(a, b);
    case NodeOp::Atan2: return f::atan2(a, b);
    case NodeOp::Min: return f::min(a, b);
    case NodeOp::Max: return f::max(a, b);
    case NodeOp::Constant:
    case NodeOp::State:
    case NodeOp::Control:
    case NodeOp::Parameter: break;
  }
  return std::nan("");
}

// ---------------------------------------------------------------------------------------------
// The graph

int ExpressionGraph::add(const ExpressionNode& n) {
  std::string key(sizeof(n.op) + 3 * sizeof(int) + sizeof(double), '\0');
  char* k = key.data();
  std::memcpy(k, &n.op, sizeof(n.op));
  std::memcpy(k + 1, &n.a, sizeof(int));
  std::memcpy(k + 1 + sizeof(int), &n.b, sizeof(int));
  std::memcpy(k + 1 + 2 * sizeof(int), &n.index, sizeof(int));
  std::memcpy(k + 1 + 3 * sizeof(int), &n.value, sizeof(double));
  if (auto it = index_.find(key); it != index_.end()) return it->second;
  nodes_.push_back(n);
  const int id = static_cast<int>(nodes_.size()) - 1;
  index_.emplace(std::move(key), id);
  return id;
}

int ExpressionGraph::leaf(NodeOp op, int index) {
  ExpressionNode n;
  n.op = op;
  n.index = index;
  n.varying = op == NodeOp::State || op == NodeOp::Control;
  return add(n);
}

int ExpressionGraph::constant(double value) {
  ExpressionNode n;
  n.op = NodeOp::Constant;
  n.value = value;
  return add(n);
}

int ExpressionGraph::unary(NodeOp op, int a) {
  const ExpressionNode& na = node(a);
  if (na.op == NodeOp::Constant) return constant(apply_op(op, na.value));
  ExpressionNode n;
  n.op = op;
  n.a = a;
  n.varying = na.varying;
  return add(n);
}

int ExpressionGraph::power_int(int a, int exponent) {
  if (exponent == 0) return constant(1.0);
  if (exponent == 1) return a;
  const ExpressionNode& na = node(a);
  if (na.op == NodeOp::Constant) return constant(apply_op(NodeOp::PowInt, na.value, 0.0, exponent));
  ExpressionNode n;
  n.op = NodeOp::PowInt;
  n.a = a;
  n.index = exponent;
  n.varying = na.varying;
  return add(n);
}

int ExpressionGraph::binary(NodeOp op, int a, int b) {
  const ExpressionNode& na = node(a);
  const ExpressionNode& nb = node(b);
  if (op == NodeOp::Pow && nb.op == NodeOp::Constant && std::abs(nb.value) <= kMaxProductExponent &&
      nb.value == std::floor(nb.value))
    return power_int(a, static_cast<int>(nb.value));
  if (na.op == NodeOp::Constant && nb.op == NodeOp::Constant) return constant(apply_op(op, na.value, nb.value));
  ExpressionNode n;
  n.op = op;
  n.a = a;
  n.b = b;
  n.varying = na.varying || nb.varying;
  return add(n);
}

// ---------------------------------------------------------------------------------------------
// The parser: tokens, then the shunting yard into reverse Polish notation, then the graph.

namespace {

enum class Tok { Number, Name, Plus, Minus, Star, Slash, Caret, LParen, RParen, Comma, End };

struct Token {
  Tok kind = Tok::End;
  int column = 0;  // 1-based
  std::string_view text;
  double value = 0.0;
};

std::string describe(const Token& t) {
  if (t.kind == Tok::End) return "the end of the expression";
  return "'" + std::string(t.text) + "'";
}

std::string printable_char(char c) {
  const auto u = static_cast<unsigned char>(c);
  if (u >= 0x20 && u < 0x7f) return std::string("'") + c + "'";
  char buf[16];
  std::snprintf(buf, sizeof buf, "byte 0x%02x", u);
  return buf;
}

std::vector<Token> tokenize(std::string_view s) {
  std::vector<Token> out;
  size_t i = 0;
  while (i < s.size()) {
    const char c = s[i];
    const int col = static_cast<int>(i) + 1;
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r') {
      ++i;
      continue;
    }
    Token t;
    t.column = col;
    if ((c >= '0' && c <= '9') || c == '.') {
      size_t j = i;
      while (j < s.size() && s[j] >= '0' && s[j] <= '9') ++j;
      if (j < s.size() && s[j] == '.') {
        ++j;
        while (j < s.size() && s[j] >= '0' && s[j] <= '9') ++j;
      }
      const bool has_digit = j > i + 1 || (s[i] >= '0' && s[i] <= '9');
      if (!has_digit) throw ExpressionError(col, "'.' is not a number");
      if (j < s.size() && (s[j] == 'e' || s[j] == 'E')) {
        size_t k = j + 1;
        if (k < s.size() && (s[k] == '+' || s[k] == '-')) ++k;
        if (k >= s.size() || s[k] < '0' || s[k] > '9')
          throw ExpressionError(col, "malformed number '" + std::string(s.substr(i, k - i)) +
                                         "': the exponent needs digits");
        while (k < s.size() && s[k] >= '0' && s[k] <= '9') ++k;
        j = k;
      }
      t.kind = Tok::Number;
      t.text = s.substr(i, j - i);
      const auto [ptr, ec] = std::from_chars(s.data() + i, s.data() + j, t.value);
      if (ec == std::errc::result_out_of_range || (ec == std::errc() && !std::isfinite(t.value)))
        throw ExpressionError(col, "number '" + std::string(t.text) + "' is out of the range of a double");
      if (ec != std::errc() || ptr != s.data() + j)
        throw ExpressionError(col, "malformed number '" + std::string(t.text) + "'");
      if (j < s.size() && (is_identifier(s.substr(j, 1))))
        throw ExpressionError(static_cast<int>(j) + 1, "a number is followed by " + printable_char(s[j]) +
                                                           " (write '*' for a product)");
      i = j;
    } else if (is_identifier(s.substr(i, 1))) {
      size_t j = i + 1;
      while (j < s.size() && (is_identifier(s.substr(j, 1)) || (s[j] >= '0' && s[j] <= '9'))) ++j;
      t.kind = Tok::Name;
      t.text = s.substr(i, j - i);
      i = j;
    } else {
      switch (c) {
        case '+': t.kind = Tok::Plus; break;
        case '-': t.kind = Tok::Minus; break;
        case '*': t.kind = Tok::Star; break;
        case '/': t.kind = Tok::Slash; break;
        case '^': t.kind = Tok::Caret; break;
        case '(': t.kind = Tok::LParen; break;
        case ')': t.kind = Tok::RParen; break;
        case ',': t.kind = Tok::Comma; break;
        default:
          throw ExpressionError(col, "unexpected character " + printable_char(c) +
                                         " (the language has numbers, names, + - * / ^, parentheses and "
                                         "function calls)");
      }
      t.text = s.substr(i, 1);
      ++i;
      if (t.kind == Tok::Star && i < s.size() && s[i] == '*')
        throw ExpressionError(col, "'**' is not an operator: write '^' for a power");
    }
    out.push_back(t);
  }
  Token end;
  end.kind = Tok::End;
  end.column = static_cast<int>(s.size()) + 1;
  out.push_back(end);
  return out;
}

// An item of the reverse Polish output.
enum class Item { Number, Name, Unary, Binary, Call };
struct RpnItem {
  Item kind;
  NodeOp op = NodeOp::Constant;
  int column = 0;
  std::string_view text;  // the name, for Name
  double value = 0.0;
};

// An entry of the operator stack.
enum class Pending { Neg, Binary, Paren, Call };
struct StackEntry {
  Pending kind;
  NodeOp op = NodeOp::Constant;
  int column = 0;
  int precedence = 0;
  int arguments = 0;  // Call: arguments seen so far
  const FunctionInfo* function = nullptr;
};

constexpr int kPrecAdd = 1, kPrecMul = 2, kPrecNeg = 3, kPrecPow = 4;

std::vector<RpnItem> to_rpn(std::string_view text) {
  const std::vector<Token> tokens = tokenize(text);
  std::vector<RpnItem> out;
  std::vector<StackEntry> stack;
  bool expect_operand = true;
  const auto pop_to_output = [&](const StackEntry& e) {
    out.push_back({e.kind == Pending::Neg ? Item::Unary : Item::Binary, e.op, e.column, {}, 0.0});
  };
  for (size_t i = 0; i < tokens.size(); ++i) {
    const Token& t = tokens[i];
    if (expect_operand) {
      switch (t.kind) {
        case Tok::Number:
          out.push_back({Item::Number, NodeOp::Constant, t.column, t.text, t.value});
          expect_operand = false;
          break;
        case Tok::Name: {
          const FunctionInfo* f = find_function(t.text);
          const bool call = tokens[i + 1].kind == Tok::LParen;
          if (call) {
            if (f == nullptr)
              throw ExpressionError(t.column, "'" + std::string(t.text) + "' is not a function (functions: sin cos "
                                              "tan asin acos atan sinh cosh tanh exp log log10 sqrt abs of one "
                                              "argument, atan2 pow min max of two)");
            stack.push_back({Pending::Call, f->op, t.column, 0, 0, f});
            ++i;  // the '('
            if (tokens[i + 1].kind == Tok::RParen)
              throw ExpressionError(t.column, "'" + std::string(t.text) + "' takes " + std::to_string(f->arity) +
                                                  " argument" + (f->arity == 1 ? "" : "s") + ", got none");
          } else {
            if (f != nullptr)
              throw ExpressionError(t.column, "'" + std::string(t.text) + "' is a function: call it as " +
                                                  std::string(t.text) + "(...)");
            out.push_back({Item::Name, NodeOp::Constant, t.column, t.text, 0.0});
            expect_operand = false;
          }
          break;
        }
        case Tok::Minus:
          stack.push_back({Pending::Neg, NodeOp::Neg, t.column, kPrecNeg, 0, nullptr});
          break;
        case Tok::Plus:
          break;  // unary plus: nothing to do
        case Tok::LParen:
          stack.push_back({Pending::Paren, NodeOp::Constant, t.column, 0, 0, nullptr});
          break;
        default:
          throw ExpressionError(t.column, "expected a number, a name, a function call or '(', found " + describe(t));
      }
      continue;
    }
    // An operator, a ',' , a ')' or the end is expected.
    NodeOp op = NodeOp::Constant;
    int prec = 0;
    switch (t.kind) {
      case Tok::Plus: op = NodeOp::Add, prec = kPrecAdd; break;
      case Tok::Minus: op = NodeOp::Sub, prec = kPrecAdd; break;
      case Tok::Star: op = NodeOp::Mul, prec = kPrecMul; break;
      case Tok::Slash: op = NodeOp::Div, prec = kPrecMul; break;
      case Tok::Caret: op = NodeOp::Pow, prec = kPrecPow; break;
      case Tok::Comma:
      case Tok::RParen:
      case Tok::End: {
        // Close the innermost group: every operator above its '(' goes to the output.
        while (!stack.empty() && (stack.back().kind == Pending::Neg || stack.back().kind == Pending::Binary)) {
          pop_to_output(stack.back());
          stack.pop_back();
        }
        if (t.kind == Tok::End) {
          if (!stack.empty())
            throw ExpressionError(stack.back().column, "'(' is never closed");
          return out;
        }
        if (stack.empty()) {
          throw ExpressionError(t.column, t.kind == Tok::Comma ? "',' outside the arguments of a function"
                                                               : "')' without a matching '('");
        }
        StackEntry& group = stack.back();
        if (t.kind == Tok::Comma) {
          if (group.kind != Pending::Call) throw ExpressionError(t.column, "',' outside the arguments of a function");
          ++group.arguments;
          if (group.arguments >= group.function->arity)
            throw ExpressionError(t.column, "'" + std::string(group.function->name) + "' takes " +
                                                std::to_string(group.function->arity) + " argument" +
                                                (group.function->arity == 1 ? "" : "s") + ", got more");
          expect_operand = true;
          continue;
        }
        if (group.kind == Pending::Call) {
          const int got = group.arguments + 1;
          if (got != group.function->arity)
            throw ExpressionError(group.column, "'" + std::string(group.function->name) + "' takes " +
                                                    std::to_string(group.function->arity) + " arguments, got " +
                                                    std::to_string(got));
          out.push_back({Item::Call, group.op, group.column, {}, 0.0});
        }
        stack.pop_back();
        continue;  // still expecting an operator
      }
      default:
        throw ExpressionError(t.column, "expected an operator, ',' or ')', found " + describe(t) +
                                            (t.kind == Tok::Name || t.kind == Tok::Number || t.kind == Tok::LParen
                                                 ? " (write '*' for a product)"
                                                 : ""));
    }
    const bool right_assoc = op == NodeOp::Pow;
    while (!stack.empty() && (stack.back().kind == Pending::Neg || stack.back().kind == Pending::Binary)) {
      const int top = stack.back().precedence;
      if (top > prec || (top == prec && !right_assoc)) {
        pop_to_output(stack.back());
        stack.pop_back();
      } else {
        break;
      }
    }
    stack.push_back({Pending::Binary, op, t.column, prec, 0, nullptr});
    expect_operand = true;
  }
  return out;  // not reached: the token list ends with End
}

std::string op_text(NodeOp op) {
  switch (op) {
    case NodeOp::Neg: return "unary '-'";
    case NodeOp::Add: return "'+'";
    case NodeOp::Sub: return "'-'";
    case NodeOp::Mul: return "'*'";
    case NodeOp::Div: return "'/'";
    case NodeOp::Pow: return "'^'";
    default:
      for (const FunctionInfo& f : expression_functions())
        if (f.op == op) return "'" + std::string(f.name) + "'";
      return "an operation";
  }
}

}  // namespace

int parse_expression(std::string_view text, const NameResolver& resolve, ExpressionGraph& graph,
                     const NameSuggester& suggest) {
  const std::vector<RpnItem> rpn = to_rpn(text);
  std::vector<int> stack;
  const auto check_finite = [&](int id, const RpnItem& item) {
    const ExpressionNode& n = graph.node(id);
    if (n.op == NodeOp::Constant && !std::isfinite(n.value))
      throw ExpressionError(item.column, op_text(item.op) + " of numbers gives " +
                                             (std::isnan(n.value) ? std::string("NaN") : std::string("an infinity")));
  };
  for (const RpnItem& item : rpn) {
    switch (item.kind) {
      case Item::Number:
        stack.push_back(graph.constant(item.value));
        break;
      case Item::Name: {
        if (item.text == "pi") {
          stack.push_back(graph.constant(std::numbers::pi));
          break;
        }
        const int id = resolve ? resolve(item.text) : -1;
        if (id < 0) {
          std::string msg = "unknown name '" + std::string(item.text) + "'";
          if (suggest) {
            const std::string s = suggest(item.text);
            if (!s.empty()) msg += " (did you mean '" + s + "'?)";
          }
          throw ExpressionError(item.column, msg);
        }
        stack.push_back(id);
        break;
      }
      case Item::Unary:
      case Item::Call:
        if (item.kind == Item::Call && is_binary(item.op)) {
          const int b = stack.back();
          stack.pop_back();
          const int a = stack.back();
          stack.back() = graph.binary(item.op, a, b);
        } else {
          stack.back() = graph.unary(item.op, stack.back());
        }
        check_finite(stack.back(), item);
        break;
      case Item::Binary: {
        const int b = stack.back();
        stack.pop_back();
        stack.back() = graph.binary(item.op, stack.back(), b);
        check_finite(stack.back(), item);
        break;
      }
    }
  }
  return stack.back();
}

std::vector<std::string> referenced_names(std::string_view text) {
  std::vector<std::string> names;
  for (const RpnItem& item : to_rpn(text)) {
    if (item.kind != Item::Name || item.text == "pi") continue;
    std::string name(item.text);
    bool seen = false;
    for (const std::string& n : names) seen = seen || n == name;
    if (!seen) names.push_back(std::move(name));
  }
  return names;
}

void evaluate_graph(const ExpressionGraph& graph, const double* x, const double* u, const double* p,
                    std::vector<double>& values) {
  values.resize(static_cast<size_t>(graph.size()));
  for (int i = 0; i < graph.size(); ++i) {
    const ExpressionNode& n = graph.node(i);
    double v = 0.0;
    switch (n.op) {
      case NodeOp::Constant: v = n.value; break;
      case NodeOp::State: v = x[n.index]; break;
      case NodeOp::Control: v = u[n.index]; break;
      case NodeOp::Parameter: v = p[n.index]; break;
      default:
        v = apply_op(n.op, values[static_cast<size_t>(n.a)], n.b >= 0 ? values[static_cast<size_t>(n.b)] : 0.0,
                     n.index);
    }
    values[static_cast<size_t>(i)] = v;
  }
}

}  // namespace nmpc
