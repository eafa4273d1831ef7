#include "nmpc/transcribe/collocation_scheme.hpp"

#include <cmath>
#include <functional>
#include <vector>

namespace nmpc {
namespace {

// Legendre polynomial P_n(x) by the three-term recurrence.
double legendre(int n, double x) {
  if (n == 0) return 1.0;
  double p0 = 1.0, p1 = x;
  for (int k = 2; k <= n; ++k) {
    const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
    p0 = p1;
    p1 = p2;
  }
  return p1;
}

// All roots of g in (lo, hi): sign changes on a fine grid, then bisection to machine precision.
// The roots needed here are simple and at least ~1/d^2 apart, far coarser than the grid.
std::vector<double> roots(const std::function<double(double)>& g, double lo, double hi) {
  std::vector<double> out;
  const int samples = 4000;
  double a = lo, ga = g(a);
  for (int i = 1; i <= samples; ++i) {
    const double b = lo + (hi - lo) * i / samples;
    const double gb = g(b);
    if (ga == 0.0) {
      out.push_back(a);
    } else if (ga * gb < 0.0) {
      double l = a, r = b, gl = ga;
      for (int it = 0; it < 200 && r - l > 1e-17; ++it) {
        const double m = 0.5 * (l + r), gm = g(m);
        if (gm == 0.0) { l = r = m; break; }
        if (gl * gm < 0.0) { r = m; } else { l = m; gl = gm; }
      }
      out.push_back(0.5 * (l + r));
    }
    a = b;
    ga = gb;
  }
  return out;
}

}  // namespace

CollocationPoints parse_collocation_points(const std::string& word) {
  if (word == "legendre") return CollocationPoints::Legendre;
  if (word == "radau") return CollocationPoints::Radau;
  throw SetupError("collocation points must be \"legendre\" or \"radau\", got \"" + word + "\"");
}

const char* to_string(CollocationPoints points) {
  return points == CollocationPoints::Legendre ? "legendre" : "radau";
}

CollocationScheme::CollocationScheme(int degree, CollocationPoints pts) : d(degree), points(pts) {
  if (d < 1 || d > 9) throw SetupError("collocation degree must be in 1..9, got " + std::to_string(d));
  std::vector<double> t;
  if (points == CollocationPoints::Legendre) {
    // Roots of P_d(2t - 1) in (0, 1).
    t = roots([this](double s) { return legendre(d, 2.0 * s - 1.0); }, 0.0, 1.0);
  } else {
    // Radau IIA: roots of P_d - P_{d-1} in (0, 1), and t = 1, where the difference vanishes exactly.
    t = roots([this](double s) { return legendre(d, 2.0 * s - 1.0) - legendre(d - 1, 2.0 * s - 1.0); },
              0.0, 1.0 - 1e-9);
    t.push_back(1.0);
  }
  if (static_cast<int>(t.size()) != d) throw SetupError("collocation: root finding failed");

  const int n = d + 1;
  tau.resize(n);
  tau[0] = 0.0;
  for (int j = 0; j < d; ++j) tau[j + 1] = t[j];

  // Barycentric weights w_r = 1 / prod_{s != r} (tau_r - tau_s).
  Vector w(n);
  for (int r = 0; r < n; ++r) {
    double prod = 1.0;
    for (int s = 0; s < n; ++s)
      if (s != r) prod *= tau[r] - tau[s];
    w[r] = 1.0 / prod;
  }
  // C(r, j) = L_r'(tau_j): off the diagonal (w_r / w_j) / (tau_j - tau_r); each column of the
  // differentiation matrix sums to zero (derivative of a constant).
  C.setZero(n, n);
  for (int j = 0; j < n; ++j) {
    double diag = 0.0;
    for (int r = 0; r < n; ++r) {
      if (r == j) continue;
      C(r, j) = (w[r] / w[j]) / (tau[j] - tau[r]);
      diag -= C(r, j);
    }
    C(j, j) = diag;
  }
  // D(r) = L_r(1) and B(r) = int_0^1 L_r, the latter by Gauss-Legendre quadrature on n points
  // (exact for the degree-d polynomial L_r).
  auto lagrange = [&](int r, double s) {
    double v = 1.0;
    for (int q = 0; q < n; ++q)
      if (q != r) v *= (s - tau[q]) / (tau[r] - tau[q]);
    return v;
  };
  std::vector<double> gx = roots([n](double s) { return legendre(n, 2.0 * s - 1.0); }, 0.0, 1.0);
  std::vector<double> gw(gx.size());
  for (size_t i = 0; i < gx.size(); ++i) {
    // Gauss-Legendre weight on [0, 1]: 1 / ((1 - x^2) P_n'(x)^2) with x = 2t - 1.
    const double x = 2.0 * gx[i] - 1.0;
    const double dp = n * (x * legendre(n, x) - legendre(n - 1, x)) / (x * x - 1.0);
    gw[i] = 1.0 / ((1.0 - x * x) * dp * dp);
  }
  D.resize(n);
  B.resize(n);
  for (int r = 0; r < n; ++r) {
    D[r] = lagrange(r, 1.0);
    double integral = 0.0;
    for (size_t i = 0; i < gx.size(); ++i) integral += gw[i] * lagrange(r, gx[i]);
    B[r] = integral;
  }
}

}  // namespace nmpc
