// The expression language of text models: precedence, associativity, unary minus, every function,
// numbers, folding and hash-consing, and every kind of error with its column. Values are checked
// by evaluating the graph against the same formula written in C++.
#include "nmpc/model/expression.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>

namespace nmpc {
namespace {

// x = (x1, x2, x3), u = (u1), p = (a, b); each name is its own leaf.
struct Env {
  ExpressionGraph g;
  double x[3] = {0.7, -1.3, 2.5};
  double u[1] = {0.4};
  double p[2] = {3.0, 0.5};
  int resolve(std::string_view n) {
    if (n == "x1") return g.leaf(NodeOp::State, 0);
    if (n == "x2") return g.leaf(NodeOp::State, 1);
    if (n == "x3") return g.leaf(NodeOp::State, 2);
    if (n == "u1") return g.leaf(NodeOp::Control, 0);
    if (n == "a") return g.leaf(NodeOp::Parameter, 0);
    if (n == "b") return g.leaf(NodeOp::Parameter, 1);
    return -1;
  }
  int parse(const std::string& text) {
    return parse_expression(text, [this](std::string_view n) { return resolve(n); }, g,
                            [](std::string_view) { return std::string("x1"); });
  }
  double eval(const std::string& text) {
    const int root = parse(text);
    std::vector<double> values;
    evaluate_graph(g, x, u, p, values);
    return values[static_cast<size_t>(root)];
  }
};

double eval(const std::string& text) {
  Env e;
  return e.eval(text);
}

// The column and message of the error `text` raises.
std::pair<int, std::string> error_of(const std::string& text) {
  Env e;
  try {
    e.parse(text);
  } catch (const ExpressionError& err) {
    return {err.column(), err.what()};
  }
  ADD_FAILURE() << "no error for '" << text << "'";
  return {-1, ""};
}

TEST(Expression, PrecedenceAndAssociativity) {
  const double x1 = 0.7, x2 = -1.3, x3 = 2.5;
  EXPECT_DOUBLE_EQ(eval("x1 + x2 * x3"), x1 + x2 * x3);
  EXPECT_DOUBLE_EQ(eval("(x1 + x2) * x3"), (x1 + x2) * x3);
  EXPECT_DOUBLE_EQ(eval("x1 - x2 - x3"), (x1 - x2) - x3);        // left-associative
  EXPECT_DOUBLE_EQ(eval("x1 / x2 / x3"), (x1 / x2) / x3);
  EXPECT_DOUBLE_EQ(eval("x1 * x2 / x3"), (x1 * x2) / x3);
  EXPECT_DOUBLE_EQ(eval("2^3^2"), 512.0);                        // right-associative: 2^(3^2)
  EXPECT_DOUBLE_EQ(eval("x3^2^0.5"), std::pow(x3, std::pow(2.0, 0.5)));
  EXPECT_DOUBLE_EQ(eval("x1 + x2^2 * x3"), x1 + x2 * x2 * x3);   // ^ before *
}

TEST(Expression, UnaryMinusBindsLooserThanPower) {
  const double x1 = 0.7, x2 = -1.3;
  EXPECT_DOUBLE_EQ(eval("-x2^2"), -(x2 * x2));   // -(x^2), not (-x)^2
  EXPECT_DOUBLE_EQ(eval("(-x2)^2"), x2 * x2);
  EXPECT_DOUBLE_EQ(eval("2^-1"), 0.5);           // a sign after ^ belongs to the exponent
  EXPECT_DOUBLE_EQ(eval("2^-3^2"), std::pow(2.0, -9.0));
  EXPECT_DOUBLE_EQ(eval("--x1"), x1);
  EXPECT_DOUBLE_EQ(eval("x1 * -x2"), x1 * -x2);
  EXPECT_DOUBLE_EQ(eval("-x1 * x2"), -x1 * x2);
  EXPECT_DOUBLE_EQ(eval("+x1 - -x2"), x1 + x2);  // unary plus is accepted
  EXPECT_DOUBLE_EQ(eval("x1 - x2^2"), x1 - x2 * x2);
}

TEST(Expression, NumbersAndConstants) {
  EXPECT_DOUBLE_EQ(eval("2"), 2.0);
  EXPECT_DOUBLE_EQ(eval("0.5"), 0.5);
  EXPECT_DOUBLE_EQ(eval(".5"), 0.5);
  EXPECT_DOUBLE_EQ(eval("5."), 5.0);
  EXPECT_DOUBLE_EQ(eval("1e-3"), 1e-3);
  EXPECT_DOUBLE_EQ(eval("2.5E+2"), 250.0);
  EXPECT_DOUBLE_EQ(eval("pi"), std::numbers::pi);
  EXPECT_DOUBLE_EQ(eval("  x1\t*\n2 "), 1.4);  // white space anywhere between tokens
}

TEST(Expression, EveryFunction) {
  const double x1 = 0.7, x2 = -1.3, x3 = 2.5, u = 0.4;
  EXPECT_DOUBLE_EQ(eval("sin(x1)"), std::sin(x1));
  EXPECT_DOUBLE_EQ(eval("cos(x1)"), std::cos(x1));
  EXPECT_DOUBLE_EQ(eval("tan(x1)"), std::tan(x1));
  EXPECT_DOUBLE_EQ(eval("asin(u1)"), std::asin(u));
  EXPECT_DOUBLE_EQ(eval("acos(u1)"), std::acos(u));
  EXPECT_DOUBLE_EQ(eval("atan(x2)"), std::atan(x2));
  EXPECT_DOUBLE_EQ(eval("sinh(x2)"), std::sinh(x2));
  EXPECT_DOUBLE_EQ(eval("cosh(x2)"), std::cosh(x2));
  EXPECT_DOUBLE_EQ(eval("tanh(x2)"), std::tanh(x2));
  EXPECT_DOUBLE_EQ(eval("exp(x2)"), std::exp(x2));
  EXPECT_DOUBLE_EQ(eval("log(x3)"), std::log(x3));
  EXPECT_DOUBLE_EQ(eval("log10(x3)"), std::log10(x3));
  EXPECT_DOUBLE_EQ(eval("sqrt(x3)"), std::sqrt(x3));
  EXPECT_DOUBLE_EQ(eval("abs(x2)"), 1.3);
  EXPECT_DOUBLE_EQ(eval("atan2(x2, x1)"), std::atan2(x2, x1));
  EXPECT_DOUBLE_EQ(eval("pow(x3, x1)"), std::pow(x3, x1));
  EXPECT_DOUBLE_EQ(eval("pow(x2, 3)"), x2 * x2 * x2);
  EXPECT_DOUBLE_EQ(eval("min(x1, x2)"), x2);
  EXPECT_DOUBLE_EQ(eval("max(x1, x2)"), x1);
  EXPECT_DOUBLE_EQ(eval("max(min(x1, x3), sin(x2 * a))"), std::max(x1, std::sin(x2 * 3.0)));
}

TEST(Expression, WholeNumberPowersAreProducts) {
  Env e;
  const int root = e.parse("x1^2");
  EXPECT_EQ(e.g.node(root).op, NodeOp::PowInt);
  EXPECT_EQ(e.g.node(root).index, 2);
  EXPECT_EQ(e.g.node(e.parse("x1^(4/2)")).op, NodeOp::PowInt);  // the exponent is folded first
  EXPECT_EQ(e.g.node(e.parse("x1^-3")).index, -3);
  EXPECT_EQ(e.g.node(e.parse("x1^2.5")).op, NodeOp::Pow);
  EXPECT_EQ(e.g.node(e.parse("x1^x2")).op, NodeOp::Pow);
  EXPECT_EQ(e.g.node(e.parse("pow(x1, 3)")).op, NodeOp::PowInt);
  EXPECT_EQ(e.parse("x1^1"), e.parse("x1"));
  EXPECT_EQ(e.g.node(e.parse("x1^0")).op, NodeOp::Constant);
  // At 0 a product is exact where exp(n log x) is not.
  e.x[0] = 0.0;
  EXPECT_EQ(e.eval("x1^2"), 0.0);
  EXPECT_EQ(e.eval("x1^3"), 0.0);
}

TEST(Expression, IdenticalSubexpressionsShareOneNodeAndNumbersFold) {
  Env e;
  const int a = e.parse("sin(x1) * x2 + 1");
  const int size = e.g.size();
  const int b = e.parse("sin(x1) * x2 + 1");
  EXPECT_EQ(a, b);
  EXPECT_EQ(e.g.size(), size);
  const int c = e.parse("2 * 3 + 4^2 - pi/pi");
  EXPECT_EQ(e.g.node(c).op, NodeOp::Constant);
  EXPECT_DOUBLE_EQ(e.g.node(c).value, 21.0);
  // Parameters are not folded (a scenario may override them) but are not varying either.
  const int d = e.parse("a * b");
  EXPECT_EQ(e.g.node(d).op, NodeOp::Mul);
  EXPECT_FALSE(e.g.node(d).varying);
  EXPECT_TRUE(e.g.node(e.parse("a * x1")).varying);
  EXPECT_TRUE(e.g.node(e.parse("u1 + 1")).varying);
}

TEST(Expression, DeepNestingNeverOverflowsTheStack) {
  const int depth = 200000;
  std::string text(depth, '(');
  text += "x1";
  text += std::string(depth, ')');
  EXPECT_DOUBLE_EQ(eval(text), 0.7);
  std::string minus(depth, '-');
  EXPECT_DOUBLE_EQ(eval(minus + "x1"), 0.7);  // an even count
  std::string sum = "x1";
  for (int i = 0; i < 100000; ++i) sum += "+x1";
  EXPECT_NEAR(eval(sum), 0.7 * 100001, 1e-6);
  std::string calls;
  for (int i = 0; i < 50000; ++i) calls += "abs(";
  calls += "x2" + std::string(50000, ')');
  EXPECT_DOUBLE_EQ(eval(calls), 1.3);
  std::string unclosed(depth, '(');
  EXPECT_EQ(error_of(unclosed + "x1").first, depth);
}

TEST(Expression, ErrorsNameTheirColumn) {
  struct Case {
    std::string text;
    int column;
    std::string message;
  };
  const std::vector<Case> cases = {
      {"", 1, "found the end of the expression"},
      {"x1 +", 5, "found the end of the expression"},
      {"x1 + * x2", 6, "found '*'"},
      {"(x1", 1, "'(' is never closed"},
      {"x1)", 3, "')' without a matching '('"},
      {"x1 x2", 4, "expected an operator, ',' or ')', found 'x2' (write '*' for a product)"},
      {"2x1", 2, "a number is followed by 'x'"},
      {"x1 ** 2", 4, "'**' is not an operator"},
      {"x1 % 2", 4, "unexpected character '%'"},
      {"x1 & 2", 4, "unexpected character '&'"},
      {"y + 1", 1, "unknown name 'y' (did you mean 'x1'?)"},
      {"sinn(x1)", 1, "'sinn' is not a function"},
      {"x1(2)", 1, "'x1' is not a function"},
      {"sin", 1, "'sin' is a function: call it as sin(...)"},
      {"sin()", 1, "'sin' takes 1 argument, got none"},
      {"sin(x1, x2)", 7, "'sin' takes 1 argument, got more"},
      {"atan2(x1)", 1, "'atan2' takes 2 arguments, got 1"},
      {"min(x1, x2, x3)", 11, "'min' takes 2 arguments, got more"},
      {"pow(x1,)", 8, "found ')'"},
      {"x1, x2", 3, "',' outside the arguments of a function"},
      {"(x1, x2)", 4, "',' outside the arguments of a function"},
      {".", 1, "'.' is not a number"},
      {"1e", 1, "the exponent needs digits"},
      {"1e400", 1, "out of the range of a double"},
      {"x1 + 1/0", 7, "'/' of numbers gives an infinity"},
      {"sqrt(-1)", 1, "'sqrt' of numbers gives NaN"},
      {"x1 + 0^-1", 7, "gives an infinity"},
      {"x1 ; x2", 4, "unexpected character ';'"},
      {"x1 \xc3\x97 x2", 4, "unexpected character byte 0xc3"},
  };
  for (const Case& c : cases) {
    const auto [column, message] = error_of(c.text);
    EXPECT_EQ(column, c.column) << "'" << c.text << "': " << message;
    EXPECT_NE(message.find(c.message), std::string::npos) << "'" << c.text << "': " << message;
  }
}

TEST(Expression, ReferencedNamesInOrderWithoutFunctionsAndPi) {
  EXPECT_EQ(referenced_names("b*sin(x1) + pi*a - x1/b"), (std::vector<std::string>{"b", "x1", "a"}));
  EXPECT_TRUE(referenced_names("2*pi").empty());
  EXPECT_THROW(referenced_names("x1 +"), ExpressionError);
}

TEST(Expression, ReservedNamesAndIdentifiers) {
  for (const FunctionInfo& f : expression_functions()) EXPECT_TRUE(is_reserved_name(f.name)) << f.name;
  EXPECT_TRUE(is_reserved_name("pi"));
  EXPECT_FALSE(is_reserved_name("x"));
  EXPECT_FALSE(is_reserved_name("double"));  // a C++ keyword is a fine name: generated code never uses it
  EXPECT_TRUE(is_identifier("_a1"));
  EXPECT_TRUE(is_identifier("T"));
  EXPECT_FALSE(is_identifier("1a"));
  EXPECT_FALSE(is_identifier("a-b"));
  EXPECT_FALSE(is_identifier(""));
  EXPECT_FALSE(is_identifier("a b"));
}

}  // namespace
}  // namespace nmpc
