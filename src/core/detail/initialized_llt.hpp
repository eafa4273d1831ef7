// An Eigen::LLT that is safe to copy before its first compute().
//
// Eigen 3.4 leaves LLT::m_info uninitialized until compute(); copying or assigning such an object
// loads an indeterminate enum (UBSan: "load of value ..., not a valid value for type
// ComputationInfo"). Factorizing the identity once sizes the workspace and defines every member.
#pragma once

#include <Eigen/Cholesky>

namespace nmpc::detail {

inline Eigen::LLT<Eigen::MatrixXd> initialized_llt(Eigen::Index n) {
  Eigen::LLT<Eigen::MatrixXd> llt(n);
  llt.compute(Eigen::MatrixXd::Identity(n, n));
  return llt;
}

}  // namespace nmpc::detail
