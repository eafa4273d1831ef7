// For tests: the sparsity patterns exactly as IPOPT receives them through nmpc's TNLP adapter
// (get_nlp_info and the structure calls of eval_jac_g / eval_h).
#pragma once

#include "nmpc/nlp/nlp_problem.hpp"

namespace nmpc::detail {

struct IpoptSparsity {
  int n = 0, m = 0;
  SparsityPattern jacobian, hessian;
};
IpoptSparsity ipopt_sparsity(NlpProblem& problem);

}  // namespace nmpc::detail
